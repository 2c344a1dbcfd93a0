"""A stage library never depends on iceoryx2 or exo-runtime: only its optional `process`
feature (the process around the stage) may pull them in. Reads `cargo metadata`."""
import json
import subprocess
import sys

meta = json.loads(subprocess.check_output(
    ["cargo", "metadata", "--format-version", "1", "--no-deps"]))
stages = {f"exo-{s}" for s in
          ("acquisition", "fusion", "synergy", "cartesian", "joint", "plant")}
bad = []
seen = set()
for pkg in meta["packages"]:
    if pkg["name"] not in stages:
        continue
    seen.add(pkg["name"])
    for dep in pkg["dependencies"]:
        if dep["kind"] is None and not dep["optional"] and (
                dep["name"].startswith("iceoryx2") or dep["name"] == "exo-runtime"):
            bad.append(f'{pkg["name"]} depends on {dep["name"]}')
for name in ("exo-types", "exo-models"):
    pkg = next(p for p in meta["packages"] if p["name"] == name)
    for dep in pkg["dependencies"]:
        if dep["kind"] is None and (dep["name"] == "iceoryx2" or dep["name"] == "exo-runtime"):
            bad.append(f"{name} depends on {dep['name']}")
if seen != stages:
    bad.append(f"stage packages missing: {sorted(stages - seen)}")
if bad:
    print("\n".join(bad))
    sys.exit(1)
print(f"stage libraries free of IPC dependencies: {', '.join(sorted(seen))}")

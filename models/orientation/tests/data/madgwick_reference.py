"""Reference vectors for exo-orientation's Madgwick filter, from the `ahrs` package (Mayitzin).

Regenerate (needs ahrs and numpy): python3 models/orientation/tests/data/madgwick_reference.py
Writes madgwick_reference.json: seeded synthetic IMU/MARG data from ahrs.Sensors, and the
quaternions of ahrs' per-sample Madgwick updates (updateIMU / updateMARG, the 2010 paper's
equations, exact norms), started from the true initial orientation.
"""
import json
import os

import ahrs
import numpy as np
from ahrs.filters import Madgwick

sensors = ahrs.Sensors(num_samples=400, freq=100.0, rng=np.random.default_rng(42))
gyr, acc, mag, truth = sensors.gyroscopes, sensors.accelerometers, sensors.magnetometers, sensors.quaternions

cases = []
for mode, gain in (("imu", 0.033), ("imu", 0.5), ("marg", 0.041), ("marg", 0.3)):
    f = Madgwick(frequency=100.0, gain=gain)
    q = truth[0].copy()
    out = []
    for k in range(1, len(gyr)):
        if mode == "imu":
            q = f.updateIMU(q, gyr[k], acc[k], dt=0.01)
        else:
            q = f.updateMARG(q, gyr[k], acc[k], mag[k], dt=0.01)
        out.append(list(q))
    cases.append({"mode": mode, "gain": gain, "q0": list(truth[0]), "quaternions": out})

data = {
    "ahrs": ahrs.__version__,
    "dt_s": 0.01,
    "gyro_radps": gyr.tolist(),
    "accel": acc.tolist(),
    "mag": mag.tolist(),
    "truth_wxyz": truth.tolist(),
    "cases": cases,
}
out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "madgwick_reference.json")
with open(out, "w") as fh:
    json.dump(data, fh)
print(f"wrote {len(cases)} cases, {len(gyr)} samples to {out} (ahrs {ahrs.__version__})")

"""Reference vectors for exo-signal's Butterworth filters, from scipy.signal.

Regenerate (needs scipy): python3 models/signal/tests/data/butterworth_reference.py
Writes butterworth_reference.json beside this script: for each case the design, the input signal,
and scipy's sosfilt (causal, zero initial state) and sosfiltfilt (zero-phase, odd padding) outputs.
"""
import json
import os

import numpy as np
import scipy
from scipy import signal

FS = 1000.0
N = 600
t = np.arange(N) / FS
rng = np.random.default_rng(7)
x = (0.8 * np.sin(2 * np.pi * 3.0 * t) + 0.3 * np.sin(2 * np.pi * 45.0 * t)
     + 0.2 * np.sin(2 * np.pi * 180.0 * t) + 0.1 * rng.standard_normal(N) + 0.5 + 2.0 * t)

CASES = [
    (2, "lowpass", [6.0], 120.0),
    (4, "lowpass", [6.0], FS),
    (5, "lowpass", [50.0], FS),
    (1, "highpass", [20.0], FS),
    (4, "highpass", [20.0], FS),
    (3, "highpass", [10.0], FS),
    (2, "bandpass", [20.0, 450.0], FS),
    (4, "bandpass", [10.0, 100.0], FS),
    (3, "bandpass", [30.0, 60.0], FS),
    (2, "bandstop", [45.0, 55.0], FS),
    (4, "bandstop", [100.0, 200.0], FS),
    (8, "lowpass", [30.0], FS),
]

cases = []
for order, kind, wn, fs in CASES:
    sos = signal.butter(order, wn if len(wn) > 1 else wn[0], btype=kind, output="sos", fs=fs)
    xin = x if fs == FS else x[:240]
    cases.append({
        "order": order,
        "kind": kind,
        "cutoff_hz": wn,
        "fs_hz": fs,
        "input": xin.tolist(),
        "sosfilt": signal.sosfilt(sos, xin).tolist(),
        "sosfiltfilt": signal.sosfiltfilt(sos, xin).tolist(),
        "sections": len(sos),
    })

out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "butterworth_reference.json")
with open(out, "w") as f:
    json.dump({"scipy": scipy.__version__, "cases": cases}, f)
print(f"wrote {len(cases)} cases to {out} (scipy {scipy.__version__})")

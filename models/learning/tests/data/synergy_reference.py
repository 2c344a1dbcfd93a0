"""Reference vectors for the EMG chain, NMF, NNLS and MLP tests (models/learning/tests/synergy_oracles.rs).

Run from this folder: python3 synergy_reference.py  (needs numpy, scipy, scikit-learn).
Writes synergy_reference.json. Versions used are recorded in the file.
"""
import json
import warnings

import numpy as np
import scipy
import sklearn
from scipy.optimize import nnls
from scipy.signal import butter, iirnotch, sosfilt, tf2sos
from sklearn.decomposition import NMF
from sklearn.neural_network import MLPRegressor

rng = np.random.default_rng(20261213)
out = {"versions": {"numpy": np.__version__, "scipy": scipy.__version__, "sklearn": sklearn.__version__}}

# Notches.
out["notch"] = []
for f0, q, fs in [(50.0, 30.0, 1000.0), (60.0, 25.0, 2000.0)]:
    b, a = iirnotch(f0, q, fs)
    out["notch"].append({"f0": f0, "q": q, "fs": fs, "b": b.tolist(), "a": a.tolist()})

# The causal EMG chain: band-pass 20-450 Hz (order 4), |x|, low-pass 6 Hz (order 2), at 1 kHz;
# and with a 50 Hz notch after the band-pass.
fs = 1000.0
x = rng.normal(size=3000) * 1e-3 * (1 + np.sin(np.arange(3000) / 300.0))
band = butter(2, [20, 450], "bandpass", fs=fs, output="sos")
env = butter(2, 6, fs=fs, output="sos")
xb = sosfilt(band, x)
notch = tf2sos(*iirnotch(50.0, 30.0, fs))
out["chain"] = {
    "fs": fs,
    "x": x.tolist(),
    "envelope": sosfilt(env, np.abs(xb)).tolist(),
    "envelope_notched": sosfilt(env, np.abs(sosfilt(notch, xb))).tolist(),
}

# NMF, multiplicative updates from a given start. sklearn: X (n x m) ~ W (n x k) H (k x m).
n, m, k = 80, 6, 3
Wt = rng.uniform(size=(k, m))
Ht = np.abs(rng.normal(size=(n, k)))
X = Ht @ Wt + 0.01 * rng.uniform(size=(n, m))
W0 = rng.uniform(0.1, 1.0, size=(n, k))
H0 = rng.uniform(0.1, 1.0, size=(k, m))
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    model = NMF(n_components=k, init="custom", solver="mu", beta_loss="frobenius", tol=0.0, max_iter=200)
    W = model.fit_transform(X, W=W0.copy(), H=H0.copy())
out["nmf"] = {
    "iterations": 200,
    "x": X.tolist(),
    "activations0": W0.tolist(),
    "synergies0": H0.tolist(),
    "activations": W.tolist(),
    "synergies": model.components_.tolist(),
}

# NNLS: min ||A h - b|| with A = synergies^T (m x k).
out["nnls"] = []
for k, m in [(3, 6), (4, 4), (5, 8), (8, 16)]:
    S = rng.uniform(size=(k, m))
    b = rng.normal(size=m) + 0.3
    h, r = nnls(S.T, b)
    out["nnls"].append({"synergies": S.tolist(), "b": b.tolist(), "h": h.tolist(), "residual": r})

# MLP forward pass: a fitted MLPRegressor's weights and its predictions.
out["mlp"] = []
Xm = rng.normal(size=(300, 5))
Ym = np.stack([np.sin(Xm[:, 0]) + Xm[:, 1] * Xm[:, 2], np.tanh(Xm[:, 3] - Xm[:, 4])], axis=1)
for act in ["relu", "tanh", "logistic"]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        net = MLPRegressor(hidden_layer_sizes=(8, 6), activation=act, max_iter=300, random_state=0).fit(Xm, Ym)
    Xt = rng.normal(size=(20, 5))
    out["mlp"].append({
        "activation": act,
        "coefs": [c.tolist() for c in net.coefs_],
        "intercepts": [c.tolist() for c in net.intercepts_],
        "x": Xt.tolist(),
        "y": net.predict(Xt).tolist(),
    })

with open("synergy_reference.json", "w") as f:
    json.dump(out, f)

"""Gripper state from the distance between fingertips: a threshold calibrated on labelled
frames, and hysteresis over time so one bad frame does not flip the state."""

from __future__ import annotations

import numpy as np


def calibrate(distances: np.ndarray, closed: np.ndarray) -> dict:
    """The distance threshold (pixels) that best separates closed (1) from open (0) frames."""
    d = np.asarray(distances, dtype=float)
    g = np.asarray(closed, dtype=int)
    ok = np.isfinite(d)
    d, g = d[ok], g[ok]
    if len(set(g.tolist())) < 2:
        raise ValueError("calibration needs labelled frames of both states, open and closed")
    cands = np.unique(d)
    mids = (cands[:-1] + cands[1:]) / 2 if len(cands) > 1 else cands
    acc = [np.mean((d < t).astype(int) == g) for t in mids]
    best = float(mids[int(np.argmax(acc))])
    gap = abs(float(np.median(d[g == 0])) - float(np.median(d[g == 1])))
    # a closed frame must fall under threshold − hysteresis to switch the state, an open one over
    # threshold + hysteresis: the band stays within half the margin to the widest labelled closed
    # frame and the narrowest open one, or a grasp as wide as the widest labelled one (a wide
    # object between the fingers) would never read as closed (session 25: 36 of 150 stack demos)
    closed_below, open_above = d[(g == 1) & (d < best)], d[(g == 0) & (d >= best)]
    margins = [best - closed_below.max()] if len(closed_below) else []
    margins += [open_above.min() - best] if len(open_above) else []
    hysteresis = min([0.15 * gap, *(m / 2 for m in margins)])
    return {"threshold_px": best, "hysteresis_px": float(hysteresis), "train_accuracy": float(max(acc))}


def states(
    distances: np.ndarray, confidence: np.ndarray, calib: dict, min_confidence: float = 0.3, window: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame state (1 closed) and a low-confidence mask; states hold through doubtful frames."""
    d = np.asarray(distances, dtype=float)
    conf = np.asarray(confidence, dtype=float)
    low = ~np.isfinite(d) | (conf < min_confidence)
    # median over a short window, ignoring doubtful frames
    sm = d.copy()
    half = window // 2
    for i in range(len(d)):
        w = d[max(0, i - half) : i + half + 1][~low[max(0, i - half) : i + half + 1]]
        sm[i] = np.median(w) if len(w) else np.nan
    t, h = calib["threshold_px"], calib["hysteresis_px"]
    out = np.zeros(len(d), dtype=int)
    state = None
    for i, v in enumerate(sm):
        if np.isfinite(v):
            if state is None:
                state = int(v < t)
            elif state == 0 and v < t - h:
                state = 1
            elif state == 1 and v > t + h:
                state = 0
        out[i] = state if state is not None else 0
    return out, low

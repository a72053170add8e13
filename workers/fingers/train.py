"""Training the fingertip detector (CPU-friendly: minutes on 2 cores) and measuring it on labels."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from core import coco
from workers.fingers.detector import INPUT, STRIDE, FingerNet, input_warp, predict_array, soft_argmax
from workers.fingers.gripper import calibrate, states


def load_images(labels: list[coco.FingerLabel], images_dir: Path) -> np.ndarray:
    imgs = []
    for lab in labels:
        img = cv2.imread(str(Path(images_dir) / lab.file_name))
        if img is None:
            raise ValueError(f"cannot read image {lab.file_name} in {images_dir}")
        imgs.append(img[..., ::-1])
    return np.stack(imgs)


def _targets(labels: list[coco.FingerLabel]) -> tuple[np.ndarray, np.ndarray]:
    pts = np.array([[[u, v] for u, v, _ in lab.tips] for lab in labels], dtype=np.float32)
    vis = np.array([[t[2] == "visible" for t in lab.tips] for lab in labels], dtype=bool)
    return pts, vis


def _augment(img: np.ndarray, pts: np.ndarray, vis: np.ndarray, rng: np.random.Generator, train: bool):
    """Warp to the network's input size with a random similarity, jitter colours, maybe mirror."""
    h, w = img.shape[:2]
    ang, scale, tx, ty, flip = 0.0, 1.0, 0.0, 0.0, False
    if train:
        ang = math.radians(rng.uniform(-6, 6))
        scale = rng.uniform(0.9, 1.1)
        tx, ty = rng.uniform(-8, 8, 2)
        flip = rng.random() < 0.5
    M = input_warp(w, h, ang, scale, tx, ty)
    out = cv2.warpAffine(img, M, (INPUT, INPUT), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    p = pts @ M[:, :2].T + M[:, 2]
    v = vis.copy()
    if flip:
        out = out[:, ::-1]
        p[:, 0] = INPUT - 1 - p[:, 0]
        p, v = p[::-1].copy(), v[::-1].copy()  # the left tip becomes the right one
    out = out.astype(np.float32)
    if train:
        out = out * rng.uniform(0.75, 1.25) * rng.uniform(0.9, 1.1, 3) + rng.uniform(-20, 20)
        out = (out - out.mean()) * rng.uniform(0.75, 1.25) + out.mean()
        out += rng.normal(0, 3, out.shape)
        if rng.random() < 0.2:
            out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.5, 1.2))
    inside = (p[:, 0] >= 0) & (p[:, 0] < INPUT) & (p[:, 1] >= 0) & (p[:, 1] < INPUT)
    return np.clip(out, 0, 255) / 255.0, p, v & inside


def _heatmaps(p: np.ndarray, v: np.ndarray, sigma: float = 1.2) -> np.ndarray:
    hm = np.zeros((2, INPUT // STRIDE, INPUT // STRIDE), dtype=np.float32)
    ys, xs = np.mgrid[0 : INPUT // STRIDE, 0 : INPUT // STRIDE]
    for k in range(2):
        if v[k]:
            gx, gy = (p[k, 0] + 0.5) / STRIDE - 0.5, (p[k, 1] + 0.5) / STRIDE - 0.5
            hm[k] = np.exp(-((xs - gx) ** 2 + (ys - gy) ** 2) / (2 * sigma**2))
    return hm


def train(
    labels: list[coco.FingerLabel],
    images_dir: Path,
    *,
    steps: int = 800,
    batch: int = 16,
    seed: int = 0,
    threads: int = 2,
    progress: Callable[[float, str], None] | None = None,
) -> dict:
    """Train a detector; returns a checkpoint dict (weights, gripper calibration, curves)."""
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    imgs = load_images(labels, images_dir)
    pts, vis = _targets(labels)
    net = FingerNet()
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=steps, pct_start=0.15)
    losses = []
    t0 = time.perf_counter()
    net.train()
    for step in range(steps):
        idx = rng.integers(0, len(imgs), batch)
        xs, hms, ps, vs = [], [], [], []
        for i in idx:
            x, p, v = _augment(imgs[i], pts[i], vis[i], rng, train=True)
            xs.append(x.transpose(2, 0, 1))
            hms.append(_heatmaps(p, v))
            ps.append(p)
            vs.append(v)
        x = torch.from_numpy(np.stack(xs)).float()
        hm = torch.from_numpy(np.stack(hms))
        pt = torch.from_numpy(np.stack(ps)).float()
        vv = torch.from_numpy(np.stack(vs))
        logits = net(x)
        loss = F.binary_cross_entropy_with_logits(logits, hm, pos_weight=torch.tensor(20.0))
        xy, _ = soft_argmax(logits)
        if vv.any():
            loss = loss + 0.05 * F.smooth_l1_loss(xy[vv], pt[vv])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if progress and (step % 20 == 0 or step == steps - 1):
            progress((step + 1) / steps, f"step {step + 1}/{steps} loss {np.mean(losses[-20:]):.4f}")
    ckpt = {
        "state_dict": net.state_dict(),
        "input": INPUT,
        "steps": steps,
        "labels": len(labels),
        "seconds": time.perf_counter() - t0,
        "loss_curve": losses[::10],
    }
    pred = predict_array(ckpt, imgs)
    closed = np.array([lab.gripper for lab in labels])
    known = np.array([g is not None for g in closed])
    # distances in small-frame pixels, as predict_array gives them for any image size
    ckpt["gripper"] = calibrate(pred["distance"][known], closed[known].astype(int))
    return ckpt


def evaluate(ckpt: dict, labels: list[coco.FingerLabel], images_dir: Path) -> dict:
    """PCK at 5 px (visible tips), mean tip error, gripper-state accuracy on labelled frames."""
    imgs = load_images(labels, images_dir)
    pts, vis = _targets(labels)
    pred = predict_array(ckpt, imgs)
    err = np.linalg.norm(pred["tips"] - pts, axis=2)[vis]
    closed = np.array([lab.gripper if lab.gripper is not None else -1 for lab in labels])
    state = (pred["distance"] < ckpt["gripper"]["threshold_px"]).astype(int)
    known = closed >= 0
    smooth, _low = states(pred["distance"], pred["confidence"].min(axis=1), ckpt["gripper"], window=1)
    return {
        "pck5": float(np.mean(err < 5.0)) if len(err) else float("nan"),
        "mean_error_px": float(err.mean()) if len(err) else float("nan"),
        "gripper_accuracy": float(np.mean(state[known] == closed[known])) if known.any() else float("nan"),
        "gripper_accuracy_hysteresis": float(np.mean(smooth[known] == closed[known])) if known.any() else float("nan"),
        "frames": len(labels),
    }

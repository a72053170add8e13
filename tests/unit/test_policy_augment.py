"""Preprocessing and augmentations: the flip's label mirror, per-sample draws, crops, bad names."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from core.action import Action, flip_vectors
from core.geometry import axis_angle, matrix_from_rot6d
from policy.augment import NAMES, Augment, AugmentationError, flip_actions
from policy.preprocess import Preprocess, from_config


def random_actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack(
        [
            Action(
                dx=rng.normal(size=3),
                dR=axis_angle(rng.normal(size=3), rng.uniform(0, 3)),
                gripper=int(rng.integers(2)),
            ).to_vector()
            for _ in range(n)
        ]
    )


def test_torch_flip_matches_core_and_is_a_rotation_and_an_involution():
    a = random_actions(32)
    flipped = flip_actions(torch.from_numpy(a)).numpy()
    np.testing.assert_allclose(flipped, flip_vectors(a), atol=1e-12)
    F = np.diag([-1.0, 1, 1])
    for v, w in zip(a, flipped, strict=True):
        R, R2 = matrix_from_rot6d(v[3:9]), matrix_from_rot6d(w[3:9])
        np.testing.assert_allclose(R2, F @ R @ F, atol=1e-9)  # the mirrored motion, exactly
        np.testing.assert_allclose(R2.T @ R2, np.eye(3), atol=1e-9)
        assert np.linalg.det(R2) == pytest.approx(1.0)
        np.testing.assert_allclose(w[:3], F @ v[:3])
    np.testing.assert_allclose(flip_actions(torch.from_numpy(flipped)).numpy(), a, atol=1e-12)


def test_flip_is_drawn_per_sample_and_image_and_label_agree():
    # an image whose left half is dark and right half bright: flipped iff its left half is bright
    img = torch.zeros(64, 3, 240, 240)
    img[..., 120:] = 1.0
    a = torch.from_numpy(random_actions(64)).float()
    out, out_a = Augment(["flip"])(img, a, torch.Generator().manual_seed(3))
    flipped = out[:, 0, 100, 10] > 0.5
    assert 10 < int(flipped.sum()) < 54  # some of the batch, not all or none
    label_flipped = torch.isclose(out_a[:, 0], -a[:, 0])
    assert torch.equal(flipped, label_flipped)
    torch.testing.assert_close(out_a[flipped], flip_actions(a[flipped]))
    torch.testing.assert_close(out_a[~flipped], a[~flipped])
    assert torch.equal(img[:, 0, 100, 10], torch.zeros(64))  # the input was left alone


def test_crops_are_exact_windows_drawn_per_sample():
    x = torch.arange(240 * 240, dtype=torch.float32).view(1, 1, 240, 240).expand(32, 3, 240, 240) / 240**2
    out, _ = Augment(["crop"])(x, torch.zeros(32, 10), torch.Generator().manual_seed(0))
    assert out.shape == (32, 3, 224, 224)
    corner = (out[:, 0, 0, 0] * 240**2).round().long()
    oy, ox = corner // 240, corner % 240
    assert (ox <= 16).all() and (oy <= 16).all() and len(set(corner.tolist())) > 20
    for i in range(32):
        torch.testing.assert_close(out[i], x[i, :, oy[i] : oy[i] + 224, ox[i] : ox[i] + 224])
    # without "crop", the centre window that inference uses
    centre, _ = Augment([])(x, torch.zeros(32, 10), torch.Generator())
    torch.testing.assert_close(centre, Preprocess().centre_crop(x))


def test_every_augmentation_together_keeps_range_shape_and_is_seeded():
    x = torch.randint(0, 256, (8, 3, 240, 240), dtype=torch.uint8)
    a = torch.from_numpy(random_actions(8)).float()
    aug = Augment(list(NAMES))
    y1, a1 = aug(x, a, torch.Generator().manual_seed(5))
    y2, a2 = aug(x, a, torch.Generator().manual_seed(5))
    y3, _ = aug(x, a, torch.Generator().manual_seed(6))
    assert y1.shape == (8, 3, 224, 224) and y1.dtype == torch.float32
    assert 0 <= float(y1.min()) and float(y1.max()) <= 1
    assert torch.equal(y1, y2) and torch.equal(a1, a2) and not torch.equal(y1, y3)


def test_jitter_and_cutout_change_pixels_per_sample():
    x = torch.full((16, 3, 240, 240), 0.5)
    x[:, 0] = 0.8
    y, _ = Augment(["jitter"])(x, torch.zeros(16, 10), torch.Generator().manual_seed(1))
    assert len(set(y[:, 0, 50, 50].tolist())) == 16
    c, _ = Augment(["cutout"])(x, torch.zeros(16, 10), torch.Generator().manual_seed(1))
    changed = (c != Preprocess().centre_crop(x)).any(1)  # (B, H, W)
    areas = changed.flatten(1).sum(1)
    boxed = areas > 0
    assert 0 < int(boxed.sum()) < 16
    assert (areas[boxed] <= 60 * 60).all() and (areas[boxed] >= 1).all()


def test_an_unknown_augmentation_is_refused_by_name():
    with pytest.raises(AugmentationError, match=r"unknown augmentation \['blur'\].*crop"):
        Augment(["crop", "blur"])


def test_preprocess_squashes_like_the_pipeline_then_takes_the_centre():
    frame = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    pre = from_config(Preprocess().to_config())
    x = pre(frame)
    small = cv2.resize(frame, (240, 240), interpolation=cv2.INTER_AREA)[8:232, 8:232] / 255.0
    expected = (small - np.array(pre.mean)) / np.array(pre.std)
    np.testing.assert_allclose(x[0].permute(1, 2, 0).numpy(), expected, atol=1e-5)
    with pytest.raises(ValueError, match="unknown preprocessing"):
        from_config({"name": "resize-250"})


def test_rotation_turns_each_sample_by_its_own_angle_within_five_degrees():
    x = torch.zeros(16, 3, 240, 240)
    x[..., 116:124] = 1.0  # a vertical bar through the centre
    out, _ = Augment(["rotate"])(x, torch.zeros(16, 10), torch.Generator().manual_seed(2))
    rows = torch.arange(224, dtype=torch.float32)
    top, bottom = out[:, 0, 20], out[:, 0, 203]  # the bar's centre of mass near the top and the bottom
    col_top = (top * rows).sum(1) / top.sum(1)
    col_bottom = (bottom * rows).sum(1) / bottom.sum(1)
    tilt = torch.rad2deg(torch.atan((col_top - col_bottom) / (203 - 20)))
    assert tilt.abs().max() <= 5.2 and tilt.std() > 1.0  # per sample, within ±5°
    assert (tilt > 0).any() and (tilt < 0).any()


def test_zoom_scales_each_sample_within_fifteen_percent_and_keeps_the_labels():
    x = torch.zeros(32, 3, 240, 240)
    x[..., 100:140, 100:140] = 1.0  # a 40-px square at the frame's centre
    a = torch.from_numpy(random_actions(32)).float()
    out, out_a = Augment(["zoom"])(x, a, torch.Generator().manual_seed(4))
    assert out.shape == (32, 3, 224, 224)
    side = out[:, 0].sum((1, 2)).sqrt()  # the square's side in the output, from its area
    assert (side >= 40 / 1.15 - 0.5).all() and (side <= 40 / 0.85 + 0.5).all()
    assert (side < 38).any() and (side > 42).any() and side.std() > 1.5  # smaller and larger, per sample
    torch.testing.assert_close(out_a, a)
    # the square stays centred: zoom alone moves no window off the frame's centre
    rows = torch.arange(224, dtype=torch.float32)
    col = (out[:, 0].sum(1) * rows).sum(1) / out[:, 0].sum((1, 2))
    assert (col - 111.5).abs().max() < 0.5


def test_zoom_with_the_crop_keeps_the_window_in_the_frame_and_its_edge_unpadded():
    x = torch.full((64, 3, 240, 240), 0.5)
    out, _ = Augment(["crop", "zoom"])(x, torch.zeros(64, 10), torch.Generator().manual_seed(7))
    torch.testing.assert_close(out, torch.full_like(out, 0.5))  # no black border where a window overhangs
    ramp = torch.arange(240, dtype=torch.float32).view(1, 1, 1, 240).expand(64, 3, 240, 240) / 240
    out, _ = Augment(["crop", "zoom"])(ramp, torch.zeros(64, 10), torch.Generator().manual_seed(7))
    left = out[:, 0, 112, 0] * 240  # the window's left edge, in the frame's columns
    assert left.min() >= -0.5 and left.std() > 2  # inside the frame, and drawn per sample

"""The robot's fast preprocessing (a table look-up on the uint8 crop) gives the policy exactly the
input that training's float path (small frame → centre crop → normalise) gives it, bit for bit, for
frames of any size and for batches; and a checkpoint's saved config rebuilds the same function."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policy.preprocess import Preprocess, from_config


@pytest.mark.parametrize("shape", [(240, 320, 3), (480, 640, 3), (240, 240, 3), (97, 131, 3)])
def test_the_table_look_up_equals_the_float_path_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    frames = [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(2)]
    frames[1][:4] = 0
    frames[1][-4:] = 255  # both ends of the table
    pre = Preprocess()
    fast = pre(frames)
    slow = pre.normalise(pre.centre_crop(pre.small_tensor(frames)))
    assert fast.shape == (2, 3, 224, 224) and fast.dtype == torch.float32
    assert torch.equal(fast, slow)
    assert torch.equal(pre(frames[0]), slow[:1])  # one frame is a batch of one
    assert fast.is_contiguous(memory_format=torch.channels_last)  # what the runtime feeds the net


def test_another_saved_normalisation_is_used_by_the_look_up_too():
    pre = from_config({**Preprocess().to_config(), "mean": [0.5, 0.25, 0.0], "std": [0.5, 1.0, 2.0], "crop": 200})
    frame = np.random.default_rng(1).integers(0, 256, (300, 200, 3), dtype=np.uint8)
    expected = pre.normalise(pre.centre_crop(pre.small_tensor(frame)))
    assert pre(frame).shape == (1, 3, 200, 200) and torch.equal(pre(frame), expected)
    assert not torch.equal(pre(frame), Preprocess(crop=200)(frame))


def test_a_frame_that_is_not_rgb_uint8_is_refused():
    with pytest.raises(ValueError, match="RGB uint8"):
        Preprocess()(np.zeros((240, 320), np.uint8))
    with pytest.raises(ValueError, match="RGB uint8"):
        Preprocess()(np.zeros((240, 320, 3), np.float32))

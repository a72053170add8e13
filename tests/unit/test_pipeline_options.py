"""The service's pipeline settings reach the pipeline's options: unset means the default, a bad
value is refused with the setting's name when the settings are read."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from server.settings import Settings
from workers.pipeline.options import PipelineOptions


def test_unset_settings_keep_the_defaults(monkeypatch):
    for name in ("DEMOAT_FRAMES_FPS", "DEMOAT_SIFT_UPSAMPLE", "DEMOAT_SFM_MAPPER"):
        monkeypatch.delenv(name, raising=False)
    assert PipelineOptions.from_settings(Settings(_env_file=None)) == PipelineOptions()


def test_the_mapper_and_the_others_come_from_the_environment(monkeypatch):
    monkeypatch.setenv("DEMOAT_SFM_MAPPER", "global")
    monkeypatch.setenv("DEMOAT_FRAMES_FPS", "5")
    monkeypatch.setenv("DEMOAT_SIFT_UPSAMPLE", "1")
    opts = PipelineOptions.from_settings(Settings(_env_file=None))
    assert (opts.mapper, opts.frames_fps, opts.upsample) == ("global", 5.0, True)
    assert opts.max_num_features == PipelineOptions().max_num_features


def test_an_unknown_mapper_is_refused_by_name(monkeypatch):
    monkeypatch.setenv("DEMOAT_SFM_MAPPER", "hierarchical")
    with pytest.raises(ValidationError, match="sfm_mapper"):
        Settings(_env_file=None)


def test_threads_are_every_core_or_a_count():
    PipelineOptions(threads=1)  # accepted
    for bad in (0, -2):
        with pytest.raises(ValueError, match="threads must be -1"):
            PipelineOptions(threads=bad)

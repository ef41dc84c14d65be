"""Shared test setup: one CPU thread, headless MuJoCo rendering (EGL unless MUJOCO_GL is set), and a
small synthetic human_motion artifact (session scope).

Fixtures other stages' tests reuse:
  human_motion_overrides  Hydra overrides of the ``data_pipeline`` config for the small data set
  human_motion_artifact   the stage-1 ``Artifact`` built from them (8 sequences, 5 objects, 20 Hz)
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

from trackrl_core.stage import headless_gl  # noqa: E402

headless_gl()  # before anything imports mujoco

import pytest  # noqa: E402

try:
    import torch  # noqa: E402

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

# 8 sequences over 2 subjects, 5 objects (ids 1 master_chef_can, 4 tomato_soup_can, 10 banana,
# 14 mug, 21 foam_brick); labels for 2 cameras so a non-master camera can be read.
SMALL_GENERATOR = {
    "num_sequences": 8, "num_subjects": 2, "object_ids": "[1,4,10,14,21]", "max_distractors": 2,
    "left_fraction": 0.3, "flipped_tag_fraction": 0.5, "gap_probability": 0.5,
    "long_gap_probability": 0.3, "label_cameras": 2, "seed": 0,
}


@pytest.fixture(scope="session")
def human_motion_overrides(tmp_path_factory) -> list[str]:
    base = tmp_path_factory.mktemp("human_motion")
    return [f"source.root={base / 'data'}", f"artifacts_dir={base / 'artifacts'}"] + [
        f"source.generator.{k}={v}" for k, v in SMALL_GENERATOR.items()]


@pytest.fixture(scope="session")
def human_motion_artifact(human_motion_overrides):
    from data_pipeline import build_human_motion
    from trackrl_core.stage import compose

    return build_human_motion(compose("data_pipeline", human_motion_overrides))

"""The ``human_motion`` artifact (stage 1 output), schema version 1.

SCHEMA = the text below; the predictor (stage 2) reads exactly these names.

File: ``<artifacts_dir>/human_motion/<key>/human_motion.mcap`` (see :mod:`trackrl_core.artifacts`).
All positions are in the canonical ``table`` frame (origin at the DexYCB AprilTag, z up, table
surface z = 0, metres; :mod:`data_pipeline.frames`), sampled at the control rate ``fps``.

* metadata ``trackrl`` (written by ArtifactWriter): stage="human_motion", schema_version=1,
  config={"source": ..., "preprocess": ...} (the resolved config sections), upstream={}.
  Real data: the source root and number of sequences are in config/summary.
* attachment ``motion.npz`` (T frames of S sequences concatenated; K = MAX_OBJECTS = 5):
    fingertips      float32 [T, 5, 3]  thumb, index, middle, ring, little (MANO joints 4,8,12,16,20)
    wrist           float32 [T, 3]     MANO joint 0
    object_pos      float32 [T, K, 3]  object frame origin; padding rows 0
    object_quat     float32 [T, K, 4]  (w, x, y, z) object -> table; padding rows identity
    seq_start       int64   [S+1]      sequence s is frames seq_start[s]:seq_start[s+1]
    seq_object_ids  int64   [S, K]     DexYCB ids 1-21 in the scene's order; 0 = padding
    seq_goal        int64   [S]        the grasped object's id (goal label 1-21)
    seq_split       int64   [S]        0 train, 1 validation
    seq_mirrored    bool    [S]        True: a left-hand sequence mirrored across y = 0
  Object k's cloud at frame t: quat_to_matrix(object_quat[t,k]) @ points + object_pos[t,k].
* attachment ``objects.npz``:
    ids             int64   [M]        DexYCB ids present in the data
    points          float32 [M, 100, 3] surface points in the object frame
                    (trackrl_core.objects.surface_points(name, 100, preprocess.points_seed, models_dir))
Log times are wall-clock (see :mod:`trackrl_core.artifacts`): ``/sequences`` and ``/summary`` at writing,
``/viz/scene`` after them at the control rate.

* JSON channel ``/sequences``: one message per sequence:
    {index, name ("<subject>/<stamp>", "#<n>" appended when a long hand gap split it), subject,
     split ("train"|"val"), goal, object_ids, num_frames, fps, mirrored,
     source_start_frame (first kept source frame), table_flipped}
* JSON channel ``/summary``: one message: the counts table (read, kept, skipped by reason,
  segments, frames, seconds, objects, mirrored, flipped, train/val sequences, timings).
* protobuf channel ``/viz/scene`` (foxglove.SceneUpdate), frame_id "table": for the first
  ``preprocess.viz_sequences`` sequences, every frame at the control rate: spheres at the 5
  fingertips + wrist (entity "hand") and each object's cloud (entities "object_<k>").
"""

from __future__ import annotations

from trackrl_core.schemas import INT, INT_LIST, NUM, STR, STR_LIST, obj

STAGE = "human_motion"
SCHEMA_VERSION = 1
MAX_OBJECTS = 5
NUM_POINTS = 100
FINGERTIP_JOINTS = (4, 8, 12, 16, 20)  # thumb, index, middle, ring, little
WRIST_JOINT = 0
# the arrays of motion.npz (documented above) -> their number of dims
MOTION_NDIM = {"fingertips": 3, "wrist": 2, "object_pos": 3, "object_quat": 3, "seq_start": 1,
               "seq_object_ids": 2, "seq_goal": 1, "seq_split": 1, "seq_mirrored": 1}
MOTION_ATTACHMENT = "motion.npz"
OBJECTS_ATTACHMENT = "objects.npz"
SEQUENCES_TOPIC = "/sequences"
SUMMARY_TOPIC = "/summary"
VIZ_TOPIC = "/viz/scene"
FRAME_ID = "table"

SEQUENCE_JSON_SCHEMA = obj({
    "index": INT, "name": STR, "subject": STR, "split": {"enum": ["train", "val"]}, "goal": INT,
    "object_ids": INT_LIST, "num_frames": INT, "fps": NUM, "mirrored": {"type": "boolean"},
    "source_start_frame": INT, "table_flipped": {"type": "boolean"},
}, required=["index", "name", "subject", "split", "goal", "object_ids", "num_frames", "fps", "mirrored"],
    title="one clip of the human motion")
SUMMARY_JSON_SCHEMA = obj({
    "source": STR, "root": STR, "sequences_read": INT, "sequences_kept": INT, "sequences_skipped": INT,
    "skipped": {"type": "object", "additionalProperties": INT}, "clips": INT, "frames": INT, "fps": NUM,
    "seconds": NUM, "objects": INT, "mirrored": INT, "table_flipped_sequences": INT, "train_clips": INT,
    "val_clips": INT, "val_groups": STR_LIST, "generation_s": NUM, "preprocess_s": NUM,
}, title="stage-1 counts and timings")

"""The typed schema of every config group: one table of (key path, type, range or choices) per group.

:func:`trackrl_core.validation.validate` checks a composed config against these tables before a stage does
any work, so a bad value is one line naming the key, the value and what is allowed (not a traceback
minutes later). The defaults themselves live in the yaml files under ``conf/``; this module only says
what a value may be. A path segment ``*`` matches every key of a mapping (e.g. every reward term).

A group whose yaml names its code (:data:`CODE_GROUPS`: ``task.module``, ``robot.module``) is declared
next to that code instead: the module's ``KEYS`` hold the rules of the group's other keys, with paths
relative to the group (``F("goal_height", 0.0)`` is ``task.goal_height``), the keys several tasks or
robots share in the module they all build on (``envs/tasks/base.py``, ``envs/robots/spec.py``,
``envs/robots/xarm7.py``). Here the group's table holds only ``module``.

Rule kinds: ``int``, ``float`` (an int is accepted), ``bool``, ``str``, ``choice`` (one of
``choices``), ``ints``/``floats``/``strs`` (a list of those, ``length`` if fixed), ``list`` (any list),
``map`` (a mapping). ``lo``/``hi`` bound a value (or every list element); ``lo_open``/``hi_open`` make
them exclusive; ``min_length``: a list's shortest length. ``null`` allows None; ``required=False``
lets the key be absent (a key that only some presets of the group define). ``ordered``: a
``[low, high]`` pair with low <= high; ``at_most``: a sibling key (same mapping) this list may not
exceed in any coordinate; ``file``: a path that must name an existing file (checked when the
validation probes the disk); ``hint``: said after a missing key's message (where the key belongs).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Rule:
    path: str
    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    length: int | None = None
    min_length: int = 0
    null: bool = False
    required: bool = True
    ordered: bool = False
    at_most: str = ""
    file: bool = False
    hint: str = ""


def I(path, lo=None, hi=None, **kw) -> Rule:  # noqa: E743  (short names keep the tables readable)
    return Rule(path, "int", lo, hi, **kw)


def F(path, lo=None, hi=None, **kw) -> Rule:
    return Rule(path, "float", lo, hi, **kw)


def Pos(path, **kw) -> Rule:
    """A float > 0."""
    return Rule(path, "float", 0.0, None, lo_open=True, **kw)


def B(path, **kw) -> Rule:
    return Rule(path, "bool", **kw)


def S(path, **kw) -> Rule:
    return Rule(path, "str", **kw)


def C(path, *choices, **kw) -> Rule:
    return Rule(path, "choice", choices=choices, **kw)


def Is(path, lo=None, hi=None, length=None, **kw) -> Rule:
    return Rule(path, "ints", lo, hi, length=length, **kw)


def Fs(path, lo=None, hi=None, length=None, **kw) -> Rule:
    return Rule(path, "floats", lo, hi, length=length, **kw)


def Ss(path, length=None, **kw) -> Rule:
    return Rule(path, "strs", length=length, **kw)


def L(path, length=None, **kw) -> Rule:
    """A list of anything (its entries are checked by the code that reads them)."""
    return Rule(path, "list", length=length, **kw)


def M(path, **kw) -> Rule:
    """A mapping (its values may have rules of their own: ``path.*``)."""
    return Rule(path, "map", **kw)


OPT = {"required": False}
# numpy's and warp's seeds are 32-bit: a larger one passes torch and fails later with a traceback
SEED_MAX = 2**32 - 1


def Seed(path, **kw) -> Rule:
    return Rule(path, "int", 0, SEED_MAX, **kw)


def shared(where: str, *rules: Rule) -> tuple[Rule, ...]:
    """``rules`` of keys whose value a shared yaml holds (``conf/task/_base.yaml``): a config that
    lacks one is told to list that yaml in its defaults."""
    hint = f"{where} holds it: list it in the yaml's defaults"
    return tuple(dataclasses.replace(r, hint=hint) for r in rules)


RUN = [  # conf/run.yaml's own keys (stage 3)
    S("device"), Seed("seed"), I("num_envs", 1), I("episode_length", 1), C("resume", "auto", True, False),
    B("profile"), I("eval.steps", 0), I("eval.worlds", 1), B("video"), I("video_interval", 1),
    I("video_length", 1), B("force"), B("progress"),
]
STAGE = [S("artifacts_dir")]                       # every stage: where the artifacts go
PREDICTOR_TRAIN = [S("device"), B("force"), B("resume"), B("progress")]   # conf/predictor_train.yaml's own keys
DATA_PIPELINE = [B("force"), B("strict")]                    # conf/data_pipeline.yaml's own keys

_MODEL = ["actor", "critic"]
ACTIVATIONS = ("elu", "selu", "relu", "crelu", "lrelu", "tanh", "sigmoid", "softplus", "gelu", "swish", "mish",
               "identity")   # rsl-rl 5.5's resolve_nn_activation
AGENT = [
    I("agent.num_steps_per_env", 1), I("agent.max_iterations", 1), F("agent.max_minutes", 0.0, null=True),
    I("agent.save_interval", 1), B("agent.check_for_nan"), B("agent.init_at_random_ep_len"),
    I("agent.minibatch_size", 1), C("agent.logger", "tensorboard", "wandb", "neptune"),
    *[r for m in _MODEL for r in (
        S(f"agent.{m}.class_name"), Is(f"agent.{m}.hidden_dims", 1, min_length=1),
        C(f"agent.{m}.activation", *ACTIVATIONS), B(f"agent.{m}.obs_normalization"),
        I(f"agent.{m}.num_points", 1), Is(f"agent.{m}.pointnet_dims", 1, min_length=1))],
    B("agent.actor.zero_mean_bias", **OPT), Pos("agent.actor.distribution_cfg.init_std"), C("agent.actor.distribution_cfg.std_type", "scalar", "log"),
    B("agent.critic.value_normalization", **OPT),
    S("agent.algorithm.class_name"), Pos("agent.algorithm.learning_rate"),
    C("agent.algorithm.schedule", "adaptive", "fixed"), Pos("agent.algorithm.desired_kl", null=True),
    Pos("agent.algorithm.max_learning_rate", **OPT), F("agent.algorithm.min_learning_rate", 0.0, **OPT),
    I("agent.algorithm.num_learning_epochs", 1), Pos("agent.algorithm.clip_param"),
    B("agent.algorithm.use_clipped_value_loss"), F("agent.algorithm.gamma", 0.0, 1.0),
    F("agent.algorithm.lam", 0.0, 1.0), F("agent.algorithm.value_loss_coef", 0.0),
    F("agent.algorithm.entropy_coef", 0.0), Pos("agent.algorithm.max_grad_norm"),
    C("agent.algorithm.optimizer", "adam", "adamw", "sgd", "rmsprop"),
    B("agent.algorithm.normalize_advantage_per_mini_batch"), F("agent.algorithm.bounds_loss_coef", 0.0, **OPT),
    B("agent.algorithm.use_mixed_precision", **OPT),
]

# the groups whose yaml names its code: {group: the factory that module defines}. The module's KEYS
# declare the group's other keys (see the module docstring).
CODE_GROUPS = {"task": "make_task", "robot": "make_robot"}
TASK = [S("task.module")]     # the rest: the KEYS of the module it names (envs/tasks/registry.py)

_FRICTION = [Fs(f"sim.contact.{k}.friction", 0.0, length=3) for k in ("hand", "arm", "object", "world")]
SIM = [
    Pos("sim.dt"), I("sim.decimation", 1), C("sim.integrator", "euler", "rk4", "implicit", "implicitfast"),
    C("sim.cone", "pyramidal", "elliptic"), C("sim.solver", "cg", "newton"), I("sim.iterations", 1),
    I("sim.ls_iterations", 1), Fs("sim.gravity", length=3), Fs("sim.solref", length=2),
    Fs("sim.solimp", length=5), *_FRICTION, I("sim.contact.*.condim", 1, 6), I("sim.contact.*.priority"),
    Fs("sim.coupling_solref", length=2), Fs("sim.coupling_solimp", length=5),
    Fs("sim.limit_solref", length=2), Fs("sim.limit_solimp", length=5),
    I("sim.nconmax", 1), I("sim.njmax", 1), B("sim.capture"),
]

ROBOT = [S("robot.module")]   # the rest: the KEYS of the module it names (envs/robots/registry.py)

_TRACK, _PI_H = "reward.terms.track", "reward.commands.pi_h"
REWARD = [
    S("reward.method"), Pos("reward.scale"), F("reward.task_weight", 0.0, **OPT),
    S("reward.terms.*.func"), F("reward.terms.*.weight"),
    S("reward.task_terms.*.func", **OPT), F("reward.task_terms.*.weight", **OPT),
    F(f"{_TRACK}.weight", 0.0, **OPT), C(f"{_TRACK}.params.norm", "l2sq", "l1mean", **OPT),
    S(f"{_TRACK}.params.command", **OPT),
    C(f"{_PI_H}.dtype", "auto", "float32", "bfloat16", **OPT), S(f"{_PI_H}.artifact", null=True, file=True, **OPT),
    I("reward.observations.fingertip_window.steps", 2, **OPT), F("reward.algorithm.style_weight", 0.0, **OPT),
]

_M, _T, _E, _G = "predictor.model", "predictor.train", "predictor.eval", "predictor.eval.guidance"
_L, _GF = "predictor.train.lead_in", "predictor.eval.guidance_far"
PREDICTOR = [
    I(f"{_M}.context", 1), I(f"{_M}.layers", 1), I(f"{_M}.heads", 1), I(f"{_M}.hidden", 1),
    Pos(f"{_M}.mlp_ratio"), Is(f"{_M}.pointnet", 1, min_length=1), I(f"{_M}.max_objects", 1), I(f"{_M}.num_points", 1),
    I(f"{_M}.vocab", 1), C(f"{_M}.position", "relative", "timestep"), I(f"{_M}.max_timestep", 1),
    C(f"{_M}.output", "delta", "absolute"),
    I(f"{_T}.epochs", 1), I(f"{_T}.checkpoint_every", 1), C(f"{_T}.select", "best_val", "last"),
    I(f"{_T}.patience", 1, null=True), I(f"{_T}.batch_size", 1), I(f"{_T}.window", 2), Pos(f"{_T}.lr"),
    F(f"{_T}.weight_decay", 0.0), I(f"{_T}.warmup_steps", 0), F(f"{_T}.min_lr_ratio", 0.0, 1.0),
    Pos(f"{_T}.grad_clip"), C(f"{_T}.loss", "mse", "l1"), F(f"{_T}.input_noise", 0.0),
    F(f"{_T}.cloud_noise", 0.0), I(f"{_T}.random_distractors", 0), I(f"{_T}.object_subsample", 0, null=True),
    F(f"{_T}.rotate_z", 0.0), F(f"{_T}.translate_xy", 0.0), B(f"{_T}.bf16"), Seed(f"{_T}.seed"),
    Is(f"{_E}.horizons", 1, min_length=1), I(f"{_E}.stride", 1), I(f"{_E}.batch_size", 1), I(f"{_E}.viz_sequences", 0),
    Is(f"{_G}.horizons", 1, min_length=1), Fs(f"{_G}.offsets_mm", 0.0), Fs(f"{_G}.lags", 0.0, 1.0),
    I(f"{_G}.lift_steps", 1), Pos(f"{_G}.lift_mm"), Pos(f"{_G}.reach_mm"), Pos(f"{_G}.rise_mm"),
    B(f"{_G}.window"), I(f"{_G}.hold_steps", 0), Seed(f"{_G}.seed"),
    I(f"{_L}.copies", 0), Fs(f"{_L}.distance_m", 0.0, length=2, ordered=True),
    Is(f"{_L}.pause_steps", 0, length=2, ordered=True), F(f"{_L}.retreat_fraction", 0.0, 1.0),
    Fs(f"{_L}.retreat_m", 0.0, length=2, ordered=True), Fs(f"{_L}.speed_mps", 0.0, length=2, ordered=True, lo_open=True),
    Fs(f"{_L}.shape_noise_m", 0.0, length=2, ordered=True), Pos(f"{_L}.lift_mm"), Seed(f"{_L}.seed"),
    Fs(f"{_GF}.distances_m", 0.0, min_length=1, lo_open=True), I(f"{_GF}.rollouts", 1), I(f"{_GF}.steps", 1),
    Pos(f"{_GF}.reach_mm"), F(f"{_GF}.away_speed", 0.0), Rule(f"{_GF}.robot_shape", "points", length=5),
    B(f"{_GF}.ablations"), Seed(f"{_GF}.seed"),
]

PREPROCESS = [
    Pos("preprocess.fps", null=True), I("preprocess.max_gap", 0), C("preprocess.long_gap", "split", "skip"),
    I("preprocess.min_frames", 2), C("preprocess.left_hand", "mirror", "skip"), Seed("preprocess.points_seed"),
    I("preprocess.viz_sequences", 0), C("preprocess.split.by", "subject", "sequence"),
    F("preprocess.split.val_fraction", 0.0, 1.0, hi_open=True), Seed("preprocess.split.seed"),
]

_GEN = "source.generator"
SOURCE = [
    C("source.name", "synthetic", "dexycb"), S("source.root", null=True), Pos("source.fps"),
    Seed(f"{_GEN}.seed", **OPT), I(f"{_GEN}.num_sequences", 1, **OPT), I(f"{_GEN}.num_subjects", 1, **OPT),
    Is(f"{_GEN}.object_ids", 1, 21, null=True, min_length=1, **OPT), I(f"{_GEN}.max_distractors", 0, 3, **OPT),
    F(f"{_GEN}.left_fraction", 0.0, 1.0, **OPT), F(f"{_GEN}.flipped_tag_fraction", 0.0, 1.0, **OPT),
    F(f"{_GEN}.gap_probability", 0.0, 1.0, **OPT), F(f"{_GEN}.long_gap_probability", 0.0, 1.0, **OPT),
    Fs(f"{_GEN}.noise_mm", 0.0, length=2, **OPT), I(f"{_GEN}.label_cameras", 1, **OPT),
]

SPEED = [B("speed.per_step_checks"), C("speed.pi_h_decoder", "fused", "ring"), C("speed.pi_h_graph", "auto", True, False),
         C("speed.pi_h_attention", "sdpa", "reduce"),
         C("speed.pi_h_compile", "default", "max-autotune-no-cudagraphs", null=True), B("speed.pi_h_prefetch"),
         C("speed.fused_adam", "auto", True, False), C("speed.compile", "auto", "default", "max-autotune-no-cudagraphs", null=True),
         C("speed.pool_first", "auto", True, False), B("speed.share_pointnet")]
RENDER = [I("render.width", 16), I("render.height", 16), I("render.world", 0), I("render.tensorboard_width", 16)]

PLAY = [  # conf/play.yaml's own keys (trackrl.play)
    S("run", null=True), S("checkpoint", null=True), S("out", null=True), I("num_envs", 1), I("worlds", 1),
    F("world_spacing", 0.0), I("steps", 1), B("video"), B("viewer"), S("device"), Seed("seed"),
]
RETARGET = [S("device"), B("force"), B("strict")]          # conf/retarget.yaml's own keys (trackrl.retarget)
IK = [I("ik.iterations", 1), Pos("ik.lr"), F("ik.palm_weight", 0.0), F("ik.smooth_weight", 0.0),
      I("ik.chunk_frames", 1)]                            # conf/retarget_ik/ (as the retarget config's ik)

GROUPS: dict[str, list[Rule]] = {
    "stage": STAGE, "run": RUN, "predictor_train": PREDICTOR_TRAIN, "data_pipeline": DATA_PIPELINE,
    "agent": AGENT, "task": TASK, "sim": SIM, "robot": ROBOT, "reward": REWARD, "predictor": PREDICTOR,
    "preprocess": PREPROCESS, "source": SOURCE, "speed": SPEED, "render": RENDER, "play": PLAY,
    "retarget": RETARGET, "ik": IK,
}
# the groups each stage's entry point reads (and so validates before any work)
STAGE1 = ("stage", "data_pipeline", "source", "preprocess")
STAGE2 = ("stage", "predictor_train", "source", "preprocess", "predictor")
PLAY_COMMAND = ("play", "render")
RETARGET_COMMAND = ("stage", "retarget", "source", "preprocess", "robot", "ik")
STAGE3 = ("stage", "run", "source", "preprocess", "predictor", "task", "robot", "sim", "reward", "agent",
          "speed", "render")

"""Stage 2 on the small synthetic human_motion artifact: training, resume, artifact, bad inputs."""

import numpy as np
import pytest
import torch

from trackrl_core.artifacts import ArtifactWriter
from trackrl_core.devices import resolve_device
from trackrl_core.errors import ArtifactError, ConfigError, DataError
from predictor import IncrementalPredictor, load_predictor, predictor_artifact
from predictor import fit as train_mod
from predictor.artifact import metrics
from predictor.data import load_motion
from trackrl_core.stage import compose, to_dict

# a very small model and short windows: a few hundred steps take seconds on one core
SMALL = ["predictor=tiny", "predictor.model.context=4", "predictor.model.hidden=32",
         "predictor.model.pointnet=[16,32]", "predictor.train.window=16", "predictor.train.batch_size=8",
         "predictor.train.warmup_steps=10", "predictor.train.lr=3e-3", "predictor.eval.stride=6",
         "predictor.eval.horizons=[2,5]", "predictor.eval.guidance.horizons=[5]",
         "predictor.eval.guidance.hold_steps=5", "predictor.train.checkpoint_every=1", "progress=false",
         "device=cpu"]


@pytest.fixture(scope="module")
def cfg_overrides(human_motion_overrides):
    return human_motion_overrides + SMALL


def pcfg(overrides, *extra):
    return to_dict(compose("predictor_train", list(overrides) + list(extra)))["predictor"]


@pytest.fixture(scope="module")
def motion(human_motion_artifact):
    return load_motion(human_motion_artifact)


def test_loss_goes_down(motion, cfg_overrides, tmp_path):
    # without input noise the one-step target is predictable (with it, part of the loss is noise)
    p = pcfg(cfg_overrides, "predictor.train.epochs=60", "predictor.train.input_noise=0.0")
    model, hist, timing = train_mod.train_predictor(p, motion, tmp_path / "ck.pt", device=torch.device("cpu"),
                                                    progress=False, log=lambda s: None)
    assert timing["total_steps"] >= 150
    first, last = hist[0]["train_loss"], hist[-1]["train_loss"]
    assert last < 0.5 * first, (first, last)


def test_resume_continues_to_the_same_step_and_weights(motion, cfg_overrides, tmp_path, monkeypatch):
    p = pcfg(cfg_overrides, "predictor.train.epochs=4")
    cpu = torch.device("cpu")
    straight, hist, _ = train_mod.train_predictor(p, motion, tmp_path / "a.pt", device=cpu, progress=False,
                                                  log=lambda s: None)
    # a run that dies in epoch 3 (index 2) ...
    real, calls = train_mod.compute_loss, {"n": 0}
    spe = hist[0]["step"]

    def dying(*a, **k):
        calls["n"] += torch.is_grad_enabled()  # count training steps, not validation batches
        if calls["n"] > 2 * spe + 1:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(train_mod, "compute_loss", dying)
    with pytest.raises(KeyboardInterrupt):
        train_mod.train_predictor(p, motion, tmp_path / "b.pt", device=cpu, progress=False, log=lambda s: None)
    assert torch.load(tmp_path / "b.pt", weights_only=False)["step"] == 2 * spe
    monkeypatch.setattr(train_mod, "compute_loss", real)
    logs = []
    resumed, hist_b, timing = train_mod.train_predictor(p, motion, tmp_path / "b.pt", device=cpu,
                                                        progress=False, log=logs.append)
    assert any("resumed" in s and f"step {2 * spe}" in s for s in logs)
    assert timing["steps_run"] == 2 * spe and timing["total_steps"] == 4 * spe
    assert [h["step"] for h in hist_b] == [h["step"] for h in hist]
    for (k, a), b in zip(straight.state_dict().items(), resumed.state_dict().values()):
        assert torch.allclose(a, b, atol=1e-6), k


@pytest.mark.parametrize("select", ["best_val", "last"])
def test_best_validation_weights_and_patience(motion, cfg_overrides, tmp_path, monkeypatch, select):
    # scripted validation losses: the best check is epoch 1; patience 2 stops after epoch 3
    p = pcfg(cfg_overrides, "predictor.train.epochs=10", "predictor.train.patience=2",
             f"predictor.train.select={select}")
    scripted, seen = iter([3.0, 1.0, 2.0, 2.5, 0.1, 0.1]), []

    def fake_val(model, *a, **k):
        seen.append({n: v.clone() for n, v in model.state_dict().items()})
        return next(scripted)

    monkeypatch.setattr(train_mod, "validation_loss", fake_val)
    logs = []
    model, hist, timing = train_mod.train_predictor(p, motion, tmp_path / "s.pt", device=torch.device("cpu"),
                                                    progress=False, log=logs.append)
    assert [h["epoch"] for h in hist] == [0, 1, 2, 3] and timing["epochs_run"] == 4   # stopped early
    assert timing["best_val_loss"] == 1.0 and any("stopping at epoch 3" in s for s in logs)
    want = seen[1] if select == "best_val" else seen[3]
    assert timing["selected_epoch"] == (1 if select == "best_val" else 3)
    for k, v in model.state_dict().items():
        assert torch.equal(v, want[k]), k
    assert any(not torch.equal(seen[1][k], seen[3][k]) for k in want)   # the two choices differ
    # a resume of the stopped run trains no further and returns the same selection
    again, hist2, timing2 = train_mod.train_predictor(p, motion, tmp_path / "s.pt", device=torch.device("cpu"),
                                                      progress=False, log=lambda s: None)
    assert timing2["steps_run"] == 0 and len(hist2) == 4 and timing2["selected_epoch"] == timing["selected_epoch"]
    for k, v in again.state_dict().items():
        assert torch.equal(v, want[k]), k


def test_linear_baseline_is_exact_on_a_linear_recurrence():
    from predictor.evaluate import fit_linear_ar, linear_ar_predict
    # x_{t+1} = x_t + 1.6 (x_t - x_{t-1}) - 0.64 (x_{t-1} - x_{t-2}): a second-order recurrence (damped
    # motion plus a drift) that the 7-weight model represents exactly; constant velocity does not
    gen = torch.Generator().manual_seed(0)
    seqs = []
    for _ in range(6):
        x = [torch.randn(5, 3, generator=gen) * 0.1 for _ in range(3)]
        for _ in range(30):
            x.append(x[-1] + 1.6 * (x[-1] - x[-2]) - 0.64 * (x[-2] - x[-3]))
        seqs.append(torch.stack(x))
    w = fit_linear_ar(seqs)
    assert w.shape == (7,)
    kp = torch.stack(seqs)[:, :-1]                                    # windows [B, W, 5, 3]
    pred, target = linear_ar_predict(kp, w), torch.stack(seqs)[:, 1:]
    assert (pred - target)[:, 7:].abs().max() < 1e-3 * target.abs().max()   # exact once 8 steps exist
    cv = 2 * kp[:, 7:] - kp[:, 6:-1]
    assert (cv - target[:, 7:]).abs().max() > 10 * (pred - target)[:, 7:].abs().max()
    assert fit_linear_ar([s[:5] for s in seqs]) is None                # nothing long enough to fit


def test_nan_loss_stops_and_keeps_last_good_checkpoint(motion, cfg_overrides, tmp_path, monkeypatch):
    p = pcfg(cfg_overrides, "predictor.train.epochs=3", "predictor.train.lead_in.copies=0")   # NaN after epoch 1
    real, calls = train_mod.compute_loss, {"n": 0}

    def nan_later(*a, **k):
        calls["n"] += torch.is_grad_enabled()
        out = real(*a, **k)
        return out * float("nan") if calls["n"] > 4 else out

    monkeypatch.setattr(train_mod, "compute_loss", nan_later)
    with pytest.raises(train_mod.TrainingDiverged, match=r"loss became nan at step .*last good checkpoint"):
        train_mod.train_predictor(p, motion, tmp_path / "c.pt", device=torch.device("cpu"), progress=False,
                                  log=lambda s: None)
    ck = torch.load(tmp_path / "c.pt", weights_only=False)
    assert ck["epoch"] >= 1 and all(np.isfinite(v.numpy()).all() for v in ck["model"].values())


def test_stage_job_artifact_cache_and_decoder(cfg_overrides, human_motion_artifact, capsys):
    over = cfg_overrides + ["predictor.train.epochs=2"]
    cfg = compose("predictor_train", over)
    logs = []
    art = predictor_artifact(cfg, log=logs.append)        # stage 1 from its cache, stage 2 trained
    assert "cache hit: human_motion" in capsys.readouterr().out
    assert art.meta.upstream == {"human_motion": human_motion_artifact.digest}
    m = metrics(art)
    one = m["eval"]["one_step_mm"]
    assert set(one) >= {"model", "constant_position", "constant_velocity", "linear_ar"} and len(one["model"]) == 5
    assert "constant_velocity" in m["table"] and "linear_ar" in m["table"] and "H=5" in m["table"]
    assert len(m["eval"]["linear_ar_weights"]) == 7
    assert (art.path.parent / "predictor_eval.png").stat().st_size > 1000
    assert art.topics().get("/predictor/rollouts", 0) > 0
    again = []
    assert predictor_artifact(cfg, log=again.append).path == art.path
    assert any("cache hit: predictor" in s for s in again)
    # the loaded model decodes a stream exactly like its batched forward
    model = load_predictor(art.path, "cpu")
    data = load_motion(human_motion_artifact)
    s = int(data.sequences(0)[0])
    a, b = int(data.seq_start[s]), int(data.seq_start[s + 1])
    from predictor.data import clouds_at
    clouds = clouds_at(data, torch.arange(a, b)[None], data.seq_rows[s:s + 1])
    kp, mask = data.fingertips[a:b][None], (data.seq_rows[s:s + 1] >= 0)[:, None].expand(1, b - a, -1)
    ref = model(kp, clouds, mask, data.seq_goal[s:s + 1])
    inc = IncrementalPredictor(model, 1, "cpu")
    out = torch.stack([inc.step(kp[:, t], clouds[:, t], mask[:, t], data.seq_goal[s:s + 1])
                       for t in range(b - a)], 1)
    assert (out - ref).abs().max() < 1e-4


def _rewrite_motion(src, path, **changes):
    """A copy of a human_motion artifact with some motion.npz arrays replaced."""
    arrays = src.arrays("motion.npz")
    arrays.update(changes.pop("arrays", {}))
    with ArtifactWriter(path, stage=changes.get("stage", "human_motion"),
                        schema_version=changes.get("schema_version", 1), config=src.meta.config) as w:
        w.attach_arrays("motion.npz", arrays)
        w.attach_arrays("objects.npz", src.arrays("objects.npz"))
    return path


def test_bad_inputs(human_motion_artifact, cfg_overrides, tmp_path, monkeypatch):
    cfg = compose("predictor_train", cfg_overrides + [f"artifacts_dir={tmp_path / 'art'}"])
    with pytest.raises(ArtifactError, match="artifact not found"):
        predictor_artifact(cfg, motion=tmp_path / "missing.mcap")
    v2 = _rewrite_motion(human_motion_artifact, tmp_path / "v2.mcap", schema_version=2)
    with pytest.raises(ArtifactError, match="schema version 2"):
        predictor_artifact(cfg, motion=v2)
    other = _rewrite_motion(human_motion_artifact, tmp_path / "other.mcap", stage="run")
    with pytest.raises(ArtifactError, match="expected 'human_motion'"):
        predictor_artifact(cfg, motion=other)
    arrays = human_motion_artifact.arrays("motion.npz")
    no_tips = {k: v for k, v in arrays.items() if k != "fingertips"}
    with ArtifactWriter(tmp_path / "notips.mcap", stage="human_motion", schema_version=1, config={}) as w:
        w.attach_arrays("motion.npz", no_tips)
        w.attach_arrays("objects.npz", human_motion_artifact.arrays("objects.npz"))
    with pytest.raises(ArtifactError, match="missing array 'fingertips'"):
        predictor_artifact(cfg, motion=tmp_path / "notips.mcap")
    all_val = _rewrite_motion(human_motion_artifact, tmp_path / "val.mcap",
                              arrays={"seq_split": np.ones_like(arrays["seq_split"])})
    with pytest.raises(DataError, match="training split is empty"):
        predictor_artifact(cfg, motion=all_val)
    longest = int(np.diff(arrays["seq_start"]).max())
    long_ctx = compose("predictor_train", cfg_overrides + [f"artifacts_dir={tmp_path / 'art'}",
                                                           f"predictor.model.context={longest + 5}"])
    with pytest.raises(ConfigError, match=r"context=\d+ is longer than every training sequence"):
        predictor_artifact(long_ctx, motion=human_motion_artifact)
    assert not list((tmp_path / "art").rglob("*.mcap"))      # nothing half-written
    with pytest.raises(ArtifactError, match="expected 'predictor'"):
        load_predictor(human_motion_artifact.path)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)   # a CPU box, also on a CUDA host
    with pytest.raises(ConfigError, match="CUDA is not available"):
        resolve_device("cuda")


def test_augmentation_is_rigid_and_adds_distractors(motion):
    from predictor.data import augment, gather, tile_windows

    win = tile_windows(motion, motion.sequences(0), 12, 7)[:6]
    b = gather(motion, win, 12, 7)
    g = torch.Generator().manual_seed(0)
    a = augment(b, motion, g, rotate_z=1.0, translate_xy=0.1, cloud_noise=0.0, random_distractors=2)

    def dists(x):  # fingertip-to-point and fingertip-to-target distances of the real objects
        real = b.obj_mask[:, 0]
        pts = x.clouds[:, 3][real]
        tips = x.kp[:, 3][real.nonzero()[:, 0]]
        return torch.cdist(tips, pts), (x.kp - x.target).norm(dim=-1)

    (d0, s0), (d1, s1) = dists(b), dists(a)
    assert torch.allclose(d0, d1, atol=1e-5) and torch.allclose(s0, s1, atol=1e-5)
    assert not torch.allclose(a.kp, b.kp)                      # it did move the scene
    assert (a.obj_mask.sum() >= b.obj_mask.sum()) and (a.obj_mask & ~b.obj_mask).any()
    assert torch.equal(a.obj_mask[:, 0], a.obj_mask[:, -1])    # distractors are static objects

"""The training loop of Π_h (:func:`train_predictor`; the cached job around it is
:mod:`predictor.build`, the command ``python -m predictor.train``).

Teacher forcing over windows of the training split (:mod:`predictor.data`), loss on the
normalised next-step error (MSE; ``l1`` as in the released code), Gaussian noise on *input*
keypoints only, scene-consistent augmentation, AdamW with linear warmup + cosine decay, gradient
clipping, bf16 autocast on CUDA. A checkpoint is written after every ``checkpoint_every`` epochs
(and the last) next to the artifact, with the validation loss;
``resume=true`` continues from it (same data order: each epoch's shuffle and augmentation are
seeded by (seed, epoch)). A stop signal (:mod:`trackrl_core.preempt`: preemption, a time limit) ends the
job after the current training step with a checkpoint of where in the epoch it stopped; launched
again, it continues with the same draws. A non-finite loss
stops the job with one message and leaves the last good checkpoint in place. TensorBoard scalars go
to ``tb_dir`` (the command's Hydra run folder).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import torch

from trackrl_core import atomic, preempt
from trackrl_core.errors import ConfigError, TrackrlError
from predictor.data import (MotionData, augment, check_trainable, gather,
                                    normalization_stats, tile_windows)
from predictor.lead_in import add_lead_ins
from predictor.model import ModelConfig, Predictor, build_model


class TrainingDiverged(TrackrlError):
    """The training loss became NaN/inf."""


def compute_loss(pred: torch.Tensor, target: torch.Tensor, score: torch.Tensor, scale: torch.Tensor,
                 kind: str) -> torch.Tensor:
    """Mean over scored positions of the per-coordinate error in units of ``scale`` (out_std)."""
    err = (pred - target) / scale
    per = err.pow(2) if kind == "mse" else err.abs()
    w = score[..., None, None].float()
    return (per * w).sum() / (w.sum() * 15).clamp_min(1)


def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    if step < warmup:
        return (step + 1) / warmup
    p = (step - warmup) / max(1, total - warmup)
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * min(1.0, p)))


def make_model(pcfg: dict, data: MotionData, train_seqs: torch.Tensor) -> Predictor:
    mcfg = ModelConfig.from_dict({**pcfg["model"], "fps": data.fps})
    model = build_model(mcfg)
    mean, std, dstd = normalization_stats(data, train_seqs)
    model.set_normalization(mean, std, dstd if mcfg.output == "delta" else std)
    return model


def train_predictor(pcfg: dict, data: MotionData, ckpt_path: Path, *, device: torch.device,
                    resume: bool = True, tb_dir: Path | None = None, progress: bool = True,
                    log=print) -> tuple[Predictor, list[dict], dict]:
    """Train and return (model on ``device`` in eval mode, per-epoch log, timing)."""
    tc = pcfg["train"]
    if tc["loss"] not in ("mse", "l1"):
        raise ConfigError(f"predictor.train.loss={tc['loss']!r}; expected mse or l1")
    ctx = int(pcfg["model"]["context"])
    train_seqs = check_trainable(data, ctx)
    # lead-ins (predictor/lead_in.py): paths back to the clips from far, still, retreating starts
    data, train_seqs = add_lead_ins(data, train_seqs, tc["lead_in"])
    val_seqs = data.sequences(1)
    torch.manual_seed(int(tc["seed"]))  # the initial weights
    model = make_model(pcfg, data, train_seqs).to(device)
    r = model.cfg.receptive_field
    longest = int(data.lengths[train_seqs].max())
    window = min(int(tc["window"]), longest - 1)   # no longer than the longest sequence needs
    windows = tile_windows(data, train_seqs, window, r)
    val_windows = tile_windows(data, val_seqs, window, r) if val_seqs.numel() else None
    data = data.to(device)
    bs = int(tc["batch_size"])
    spe = math.ceil(windows.shape[0] / bs)
    total = int(tc["epochs"]) * spe
    warm = min(int(tc["warmup_steps"]), max(1, total // 10))
    opt = torch.optim.AdamW(model.parameters(), lr=float(tc["lr"]), weight_decay=float(tc["weight_decay"]))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, total, warm, float(tc["min_lr_ratio"])))
    epoch, step, history = 0, 0, []
    # Model selection: a 19 M-parameter model overfits a small data set (the synthetic default: best
    # validation loss near epoch 200 of 2000, then rising 7x), so the weights of the best validation
    # check are kept and returned (``select: best_val``); ``patience`` ends training once that many
    # epochs passed without a new best.
    select = str(tc["select"])
    if select not in ("best_val", "last"):
        raise ConfigError(f"predictor.train.select={select!r}; expected best_val or last")
    patience = tc["patience"]
    best = None  # {"epoch", "val_loss", "state"}: the best validation check so far

    def out_of_patience(last_epoch: int) -> bool:
        return patience is not None and best is not None and last_epoch - best["epoch"] >= int(patience)
    ck, ck_from = load_checkpoint(ckpt_path, device, log) if resume else (None, None)
    within = None
    if ck is not None:
        try:
            model.load_state_dict(ck["model"])
            opt.load_state_dict(ck["optim"])
            sched.load_state_dict(ck["sched"])
        except (RuntimeError, KeyError, ValueError) as e:
            raise ConfigError(f"{ck_from}: checkpoint does not fit this predictor config ({type(e).__name__}: "
                              f"{str(e).splitlines()[0]}); force=true retrains from scratch") from None
        epoch, step, history, best = ck["epoch"], ck["step"], ck["history"], ck.get("best")  # older ones: none
        within = ck.get("within")   # a stop inside an epoch: where in it
        log(f"[predictor] resumed from {ck_from}: epoch {epoch}, step {step}")
    writer = None
    if tb_dir is not None:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(str(tb_dir))
    autocast = device.type == "cuda" and bool(tc["bf16"])
    log(f"[predictor] {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M params, "
        f"{windows.shape[0]} windows of {window} steps (receptive field {r}), {spe} steps/epoch, "
        f"{total} steps on {device}")
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=total, initial=step, desc="predictor", dynamic_ncols=True, mininterval=2)
    t0, steps_run = time.perf_counter(), 0
    noise = float(tc["input_noise"])
    every = max(1, int(tc["checkpoint_every"]))
    aug = dict(rotate_z=float(tc["rotate_z"]), translate_xy=float(tc["translate_xy"]),
               cloud_noise=float(tc["cloud_noise"]), random_distractors=int(tc["random_distractors"]),
               object_subsample=tc["object_subsample"])
    done = bool(history) and out_of_patience(history[-1]["epoch"])   # a resumed run that had stopped
    while epoch < int(tc["epochs"]) and not done:
        model.train()
        gen = torch.Generator(device=device).manual_seed(int(tc["seed"]) * 100003 + epoch)
        order = torch.randperm(windows.shape[0], generator=torch.Generator().manual_seed(
            int(tc["seed"]) * 100003 + epoch))
        losses, first = [], 0
        if within is not None:   # stopped inside this epoch: its batches from there, the same draws
            first, losses = int(within["batch"]), list(within["losses"])
            gen.set_state(within["gen"].cpu())
            within = None
        for i in range(first, spe):
            b = gather(data, windows[order[i * bs:(i + 1) * bs]].to(device), window, r)
            b = augment(b, data, gen, **aug)
            kp_in = b.kp + noise * torch.randn(b.kp.shape, generator=gen, device=device) if noise > 0 else b.kp
            with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
                pred = model(kp_in, b.clouds, b.obj_mask, b.label, timestep=b.timestep)
            loss = compute_loss(pred.float(), b.target, b.score, model.out_std, tc["loss"])
            lv = float(loss.detach())
            if not math.isfinite(lv):
                raise TrainingDiverged(
                    f"predictor training: loss became {lv} at step {step} (epoch {epoch}); stopped. The "
                    f"last good checkpoint is kept at {ckpt_path}" + ("" if ckpt_path.is_file() else
                    " (none yet: failed in the first epoch)") + ". Try a lower predictor.train.lr.")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
            opt.step()
            sched.step()
            step += 1
            steps_run += 1
            losses.append(lv)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(epoch=epoch, loss=f"{lv:.4f}")
            if writer is not None:
                writer.add_scalar("train/loss", lv, step)
                writer.add_scalar("train/lr", sched.get_last_lr()[0], step)
            # a stop signal acts after this step, not at the epoch's end (minutes away for the paper Π_h on a CPU)
            if i + 1 < spe and preempt.received():
                save_checkpoint(ckpt_path, model, opt, sched, epoch, step, history, best,
                                within={"batch": i + 1, "losses": losses, "gen": gen.get_state()})
                for closing in (bar, writer):
                    if closing is not None:
                        closing.close()
                preempt.check(f"step {i + 1} of {spe} of epoch", epoch)
        entry = {"epoch": epoch, "step": step, "train_loss": sum(losses) / len(losses)}
        epoch += 1
        keep = epoch % every == 0 or epoch == int(tc["epochs"])
        if keep and val_windows is not None and val_windows.numel():
            entry["val_loss"] = validation_loss(model, data, val_windows, window, r, tc["loss"],
                                                int(pcfg["eval"]["batch_size"]), autocast)
        history.append(entry)
        if "val_loss" in entry and (best is None or entry["val_loss"] < best["val_loss"]):
            best = {"epoch": entry["epoch"], "val_loss": entry["val_loss"],
                    "state": {k: v.detach().clone().cpu() for k, v in model.state_dict().items()}}
        stop = "val_loss" in entry and out_of_patience(entry["epoch"])
        if writer is not None:
            for k in ("train_loss", "val_loss"):
                if k in entry:
                    writer.add_scalar(f"epoch/{k}", entry[k], step)
        if keep or stop:  # small data sets make short epochs: checkpoint every `checkpoint_every` epochs
            save_checkpoint(ckpt_path, model, opt, sched, epoch, step, history, best)
        if stop:
            log(f"[predictor] no better validation loss for {patience} epochs (best {best['val_loss']:.4g} at "
                f"epoch {best['epoch']}): stopping at epoch {epoch - 1}")
            break
        if epoch < int(tc["epochs"]) and preempt.received():  # a stop signal: leave at this epoch's end,
            if not keep:                                         # resumable from its checkpoint
                save_checkpoint(ckpt_path, model, opt, sched, epoch, step, history, best)
            for closing in (bar, writer):
                if closing is not None:
                    closing.close()
            preempt.check("epoch", epoch - 1)
    if bar is not None:
        bar.close()
    if writer is not None:
        writer.close()
    dt = time.perf_counter() - t0
    timing = {"train_seconds": dt, "steps_run": steps_run, "total_steps": step,
              "steps_per_second": steps_run / dt if dt > 0 else 0.0, "device": str(device),
              "window": window, "windows": int(windows.shape[0]), "epochs_run": epoch,
              "select": select, "selected_epoch": epoch - 1,
              "best_val_loss": None if best is None else best["val_loss"]}
    if select == "best_val" and best is not None:
        model.load_state_dict(best["state"])
        timing["selected_epoch"] = best["epoch"]
        log(f"[predictor] weights of epoch {best['epoch']} (best validation loss {best['val_loss']:.4g})")
    return model.eval(), history, timing


@torch.no_grad()
def validation_loss(model, data, windows, window, r, kind, bs, autocast) -> float:
    model.eval()
    tot, n = 0.0, 0.0
    for i in range(0, windows.shape[0], bs):
        b = gather(data, windows[i:i + bs].to(data.fingertips.device), window, r)
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
            pred = model(b.kp, b.clouds, b.obj_mask, b.label, timestep=b.timestep)
        w = float(b.score.sum())
        tot += float(compute_loss(pred.float(), b.target, b.score, model.out_std, kind)) * w
        n += w
    model.train()
    return tot / max(n, 1.0)


def previous_checkpoint(path: Path) -> Path:
    """Where the checkpoint before ``path``'s newest one is kept (the fallback if that one is unreadable)."""
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def save_checkpoint(path: Path, model, opt, sched, epoch, step, history, best=None, within=None) -> None:
    """Atomic (temporary file, fsync, rename): a kill mid-write leaves the previous checkpoint intact.
    The one it replaces is kept as :func:`previous_checkpoint` (a file corrupted later on disk then
    costs ``checkpoint_every`` epochs, not the whole run); an unreadable one was moved aside when it was
    skipped (:func:`load_checkpoint`), so it never replaces the good backup. ``within``: a stop inside
    epoch ``epoch`` (the next batch, the epoch's losses so far, its generator's state)."""
    data = atomic.torch_bytes({"model": model.state_dict(), "optim": opt.state_dict(), "sched": sched.state_dict(),
                               "epoch": epoch, "step": step, "history": history, "best": best, "within": within})

    def keep_previous() -> None:
        if path.is_file():
            os.replace(path, previous_checkpoint(path))
    atomic.write_bytes(path, data, before_rename=keep_previous)


def unreadable_checkpoint(path: Path) -> Path:
    """Where a checkpoint that failed to load is moved (kept for a look, out of the rotation)."""
    return path.with_name(f"{path.stem}.unreadable{path.suffix}")


def load_checkpoint(path: Path, device, log=print) -> tuple[dict | None, Path | None]:
    """The newest loadable of ``path`` and :func:`previous_checkpoint`, with a warning naming each one
    skipped as unreadable, which is moved to :func:`unreadable_checkpoint` (else the next save would
    rotate it over the good backup); (None, None) if neither loads (training starts from scratch)."""
    for candidate in (path, previous_checkpoint(path)):
        if not candidate.is_file():
            continue
        try:
            ck = torch.load(candidate, map_location=device, weights_only=False)
            if not isinstance(ck, dict) or not {"model", "optim", "sched", "epoch", "step", "history"} <= set(ck):
                raise ValueError("not a stage-2 checkpoint")
            return ck, candidate
        except Exception as e:  # truncated, corrupt or foreign: the next older one, or from scratch
            aside = unreadable_checkpoint(candidate)
            log(f"[predictor] warning: skipping unreadable checkpoint {candidate} ({type(e).__name__}: "
                f"{str(e).splitlines()[0] if str(e) else ''}); moved to {aside.name}")
            os.replace(candidate, aside)
    return None, None

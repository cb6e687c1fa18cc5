"""A resumable GOPT training run in one directory.

`DIR/state.safetensors` (exact training state), `DIR/train.csv` (log), `DIR/curve.png`
(learning curve), `DIR/latest.safetensors|json` and `DIR/best.safetensors|json`
(policy checkpoints; best by deterministic eval Uti). The log and the state are written
together at each checkpoint, so after a kill the run resumes from the last checkpoint
with a log that matches it, and continues bit-exactly.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from policy.checkpoint import (
    load_policy_checkpoint,
    read_train_state,
    restore_train_state,
    save_policy,
    save_train_state,
)
from policy.dataset import DEFAULT_DATASET, Dataset, load_dataset
from policy.bounds import check_fields, one_of, within
from policy.errors import InputError
from policy.files import atomic_write, atomic_write_text, sha256_file
from policy.network import widen_into
from policy.ppo import MAX_LEARNING_RATE, MAX_TOTAL_STEPS, PPOTrainer, TrainConfig, greedy_evaluate

STATE_FILE = "state.safetensors"
LOG_COLUMNS = (
    "env_steps", "updates", "episodes", "episode_uti", "episode_num", "policy_loss", "value_loss",
    "entropy", "approx_kl", "clipfrac", "lr", "steps_per_s", "eval_uti", "eval_num", "wall_s",
)


@dataclass(frozen=True)
class RunOptions:
    out_dir: Path
    device: str = one_of("cpu", ("cpu", "cuda"))
    eval_every: int = within(200_000, f"[0, {MAX_TOTAL_STEPS}]")  # env steps; 0: never
    eval_instances: int = within(100, "[0, 1000000]")  # 0: none
    eval_dataset: Path = DEFAULT_DATASET
    checkpoint_every: int = within(100_000, f"[1, {MAX_TOTAL_STEPS}]")  # env steps
    init_from: Path | None = None  # policy checkpoint whose weights start a fresh run (ignored on resume)
    # the lr horizon and the peak lr a resumed run's schedule moves to; None keeps the run's own
    total_steps: int | None = within(None, f"[1, {MAX_TOTAL_STEPS}]")
    learning_rate: float | None = within(None, f"(0, {MAX_LEARNING_RATE:g}]")
    log_every: int = within(6_400, f"[1, {MAX_TOTAL_STEPS}]")  # env steps per CSV row (means over the updates in between)
    progress: bool = True

    def __post_init__(self) -> None:
        check_fields(self, "")  # the fields are the flags of `gopt-cell train`


def eval_dataset_for(path: Path, bin_size: tuple[int, int, int], instances: int) -> Dataset:
    """The first `instances` of the test file, in the training bin (scaled when the bin is a multiple)."""
    data = load_dataset(path).head(instances)
    if tuple(data.bin_size) == tuple(bin_size):
        return data
    ratios = {b / a for a, b in zip(data.bin_size, bin_size)}
    if len(ratios) == 1 and (s := ratios.pop()) == int(s) and s >= 1:
        return data.scaled(int(s))
    return data.with_bin(bin_size)


def start_from_checkpoint(trainer: PPOTrainer, path: Path) -> dict:
    """Load a policy checkpoint's weights into a fresh trainer (fine-tuning: Adam, lr
    schedule and step count start anew); returns its provenance for the records. A
    checkpoint with narrower transformer MLPs is widened into the run's (`widen_into`)."""
    net, meta = load_policy_checkpoint(path)
    mine = trainer.net.config
    if net.config == mine:
        trainer.net.load_state_dict(net.state_dict())
    elif replace(net.config, ffn_expansion=mine.ffn_expansion) == mine and net.config.ffn_expansion < mine.ffn_expansion:
        widen_into(trainer.net, net.state_dict())
    else:
        raise InputError(f"--init-from {path}: network {net.config} does not match this run's {mine}")
    return {"path": str(path), "sha256": sha256_file(path), "env_steps": meta.get("env_steps"), "eval": meta.get("eval")}


class TrainingRun:
    def __init__(self, config: TrainConfig, options: RunOptions, resume: bool | None = None,
                 eval_data: Dataset | None = None, stream: dict | None = None):
        """resume None: continue when the directory has a state, else start fresh;
        True: a state must exist; False: a state must not exist. `eval_data`: the instances
        evaluated (their first `eval_instances`) in place of the test file, in their own bin;
        `stream`: what the items stand for (the cell's stream, `cell.item_stream`), recorded
        with every checkpoint. A resumed run keeps its own of both (the instances are saved
        with the state)."""
        self.options = options
        out = Path(options.out_dir)
        state_path = out / STATE_FILE
        if resume is True and not state_path.exists():
            raise InputError(f"--resume: no training state in {out}")
        if resume is False and state_path.exists():
            raise InputError(f"{out} already holds a training run; resume it or choose another --out")
        self.rows: list[dict] = []
        self.best_eval_uti = -math.inf
        self.wall_s = 0.0
        self.init_from: dict | None = None
        self.stream = stream
        self.notes: list[str] = []  # what the caller should tell the user before the run starts
        self.resumed = False  # whether this run continues a saved state (a new run: False)
        if state_path.exists():
            if options.init_from is not None:
                self.notes.append(f"{out} holds a run, so it resumes from its own state; "
                                  f"--init-from {options.init_from} only seeds a new run")
            state, tensors = read_train_state(state_path)
            config = TrainConfig.from_dict(state["config"])
            schedule = {"total_steps": options.total_steps, "learning_rate": options.learning_rate}
            config = replace(config, ppo=replace(config.ppo, **{k: v for k, v in schedule.items() if v is not None}))
            self.trainer = PPOTrainer(config, device=options.device)
            if (moved := restore_train_state(self.trainer, state, tensors, state_path)) is not None:
                self.notes.append(moved)
            self.best_eval_uti = float(state.get("best_eval_uti", -math.inf))
            self.wall_s = float(state.get("wall_s", 0.0))
            self.init_from = state.get("init_from")
            self.stream = state.get("stream")
            eval_data = None
            if "run.eval_items" in tensors:
                saved, items = state["eval_data"], tensors["run.eval_items"].numpy()
                eval_data = Dataset(tuple(saved["bin_size"]), items, np.unique(items[items[..., 0] > 0], axis=0),
                                    saved["description"])
            self.rows = self._read_log(out / "train.csv", self.trainer.global_step)
            self.resumed = True
            self.notes.append(self._resume_note(out))
        else:
            self.trainer = PPOTrainer(config, device=options.device)
            if options.init_from is not None:
                self.init_from = start_from_checkpoint(self.trainer, Path(options.init_from))
        self.config = self.trainer.config
        if self.trainer.precision_note:
            self.notes.append(self.trainer.precision_note)
        if options.eval_every == 0 or options.eval_instances == 0:
            self.eval_data = None
        elif eval_data is not None:
            self.eval_data = eval_data.head(min(options.eval_instances, len(eval_data.items)))
        else:
            self.eval_data = eval_dataset_for(options.eval_dataset, self.config.env.bin_size, options.eval_instances)
        self.eval_name = Path(options.eval_dataset).name if eval_data is None else eval_data.description
        self.own_eval = eval_data  # the instances given in place of the test file, saved with the state

    def _eval_data_record(self) -> dict:
        if self.own_eval is None:
            return {}
        return {"eval_data": {"bin_size": list(self.own_eval.bin_size), "description": self.own_eval.description}}

    def _resume_note(self, out: Path) -> str:
        step, ppo = self.trainer.global_step, self.trainer.config.ppo
        if step >= ppo.total_steps:
            return (f"{out} is at {step:,} env steps, its horizon: nothing left to train "
                    f"(--total-steps N > {step:,} goes on)")
        schedule = (f"lr {self.trainer.learning_rate():.3g}, decaying linearly to 0 at {ppo.total_steps:,}"
                    if ppo.anneal_lr else f"lr {ppo.learning_rate:.3g} up to {ppo.total_steps:,}")
        return f"resuming {out} at {step:,} env steps: {schedule}"

    # ------------------------------------------------------------------ log
    @staticmethod
    def _read_log(path: Path, up_to_step: int) -> list[dict]:
        if not path.exists():
            return []
        with path.open() as f:
            return [r for r in csv.DictReader(f) if int(float(r["env_steps"])) <= up_to_step]

    def _write_log(self) -> None:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.options.out_dir / "train.csv", buf.getvalue())

    def _plot(self) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        steps = np.array([float(r["env_steps"]) for r in self.rows])
        train = np.array([float(r["episode_uti"] or "nan") for r in self.rows])
        evals = np.array([float(r["eval_uti"] or "nan") for r in self.rows])
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(steps / 1e6, train, label="training episodes (sampled actions)", lw=1)
        has_eval = ~np.isnan(evals)
        if has_eval.any():
            ax.plot(steps[has_eval] / 1e6, evals[has_eval], "o-", label="deterministic eval (test file)")
        ax.set_xlabel("env steps (M)")
        ax.set_ylabel("utilization")
        ax.set_title(f"GOPT on bin {'x'.join(map(str, self.config.env.bin_size))}")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        atomic_write(self.options.out_dir / "curve.png", lambda tmp: fig.savefig(tmp, format="png", dpi=110))
        plt.close(fig)

    # ------------------------------------------------------------------ checkpoints
    def evaluate(self) -> dict:
        data = self.eval_data
        result = greedy_evaluate(self.trainer.net, data.items, replace(self.config.env, bin_size=data.bin_size),
                                 self.options.device)
        return {**result, "dataset": self.eval_name}

    def policy_info(self, evaluation: dict | None) -> dict:
        return {
            "env_steps": self.trainer.global_step,
            "updates": self.trainer.updates,
            "config": self.config.to_dict(),
            "env": {"bin_size": list(self.config.env.bin_size), "normalization": self.config.env.normalization,
                    "n_ems": self.config.env.n_ems},
            "eval": evaluation,
            "wall_s": self.wall_s,
            "init_from": self.init_from,
            "stream": self.stream,
        }

    def checkpoint(self, evaluation: dict | None) -> None:
        out = self.options.out_dir
        self._write_log()
        save_policy(out / "latest.safetensors", self.trainer.net, self.policy_info(evaluation))
        save_train_state(out / STATE_FILE, self.trainer,
                         {"best_eval_uti": self.best_eval_uti, "wall_s": self.wall_s, "init_from": self.init_from,
                          "stream": self.stream, **self._eval_data_record()},
                         None if self.own_eval is None else {"eval_items": self.own_eval.items})
        if self.rows:
            self._plot()

    # ------------------------------------------------------------------ loop
    def run(self) -> dict:
        opts, tr = self.options, self.trainer
        total = self.config.ppo.total_steps
        pending: list[dict] = []
        last_eval: dict | None = None
        next_log = (tr.global_step // opts.log_every + 1) * opts.log_every
        next_eval = (tr.global_step // opts.eval_every + 1) * opts.eval_every if opts.eval_every > 0 else math.inf
        next_ckpt = (tr.global_step // opts.checkpoint_every + 1) * opts.checkpoint_every
        bar = tqdm(total=total, initial=min(tr.global_step, total), unit="step", unit_scale=True,
                   disable=not opts.progress, desc=f"train ({opts.device})")
        while tr.global_step < total:
            t0 = time.perf_counter()
            pending.append(tr.iterate())
            self.wall_s += time.perf_counter() - t0
            bar.update(self.config.ppo.batch_size)
            row = None
            if tr.global_step >= next_log or tr.global_step >= total:
                row = self._aggregate(pending)
                pending = []
                next_log += opts.log_every
            if self.eval_data is not None and (tr.global_step >= next_eval or tr.global_step >= total):
                last_eval = self.evaluate()
                next_eval += opts.eval_every
                if row is None:
                    row, pending = self._aggregate(pending), []
                row.update(eval_uti=last_eval["uti"], eval_num=last_eval["num"])
                if last_eval["uti"] > self.best_eval_uti:
                    self.best_eval_uti = last_eval["uti"]
                    save_policy(opts.out_dir / "best.safetensors", tr.net, self.policy_info(last_eval))
            if row is not None:
                self.rows.append(row)
                bar.set_postfix(uti=f"{row['episode_uti']:.3f}", sps=f"{row['steps_per_s']:.0f}",
                                **({"eval": f"{last_eval['uti']:.3f}"} if last_eval else {}))
            # checkpoint at the first log row after the interval, so no partial rows are logged
            if (tr.global_step >= next_ckpt and not pending) or tr.global_step >= total:
                if pending:
                    self.rows.append(self._aggregate(pending))
                    pending = []
                self.checkpoint(last_eval)
                next_ckpt += opts.checkpoint_every
        bar.close()
        return {
            "env_steps": tr.global_step,
            "updates": tr.updates,
            "out": str(opts.out_dir),
            "device": opts.device,
            "best_eval_uti": self.best_eval_uti if self.best_eval_uti > -math.inf else None,
            "last_eval": last_eval,
            "wall_s": self.wall_s,
        }

    def _aggregate(self, rows: list[dict]) -> dict:
        """One CSV row from the updates since the last one (episode means weighted by count)."""
        last = rows[-1]
        n_ep = sum(r["episodes"] for r in rows)
        def weighted(key: str) -> float:
            return sum(r[key] * r["episodes"] for r in rows if r["episodes"]) / n_ep if n_ep else float("nan")
        out = {k: float(np.mean([r[k] for r in rows])) for k in ("policy_loss", "value_loss", "entropy", "approx_kl",
                                                                 "clipfrac", "steps_per_s")}
        out.update(env_steps=last["env_steps"], updates=last["updates"], lr=last["lr"], episodes=n_ep,
                   episode_uti=weighted("episode_uti"), episode_num=weighted("episode_num"),
                   eval_uti="", eval_num="", wall_s=round(self.wall_s, 2))
        return out


def set_threads(threads: int | None) -> None:
    if threads is not None:  # `--threads` is checked by its flag
        torch.set_num_threads(threads)

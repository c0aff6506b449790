"""The training loop: self-supervised (pseudo-labels) or supervised (SemanticFlow_sup),
on one device or under ``torchrun`` with DistributedDataParallel.

Reproducibility: the data order is a function of (seed, step) — pair ``g`` of the global
stream is ``randperm(n, seed + epoch)[g mod n]`` — and L_DOM's pairs are drawn from a
generator seeded by (seed, step, rank), so ``resume`` continues bit-identically on a CPU.

Run folder: ``config.json`` (the resolved config), ``metrics.jsonl`` (every term per
step), ``ckpt_<step>.pt`` every ``checkpoint_every`` steps and ``last.pt``, all written
atomically; ``summary.json`` at the end (under DDP it records whether every rank ended
with identical weights).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
import torch.nn.functional as F

from ..atomic import atomic_path
from ..errors import InputError
from ..losses.total import loss_terms, total
from ..model.network import SemanticFlowNet
from .checkpoint import load_checkpoint, save_checkpoint
from .config import TrainConfig
from .data import TrainingPairs, TrainSample, pack, prepare_labels, scene_files


@dataclass(frozen=True)
class TrainResult:
    steps: int
    final_loss: float
    run_dir: Path
    ddp_identical: bool | None


def _dist() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def sample_index(seed: int, g: int, n: int) -> int:
    """The g-th pair of the global training stream."""
    epoch, k = divmod(g, n)
    return int(torch.randperm(n, generator=torch.Generator().manual_seed(seed + epoch))[k])


def supervised_terms(logits, flow, s: TrainSample, device) -> dict[str, torch.Tensor]:
    """EPE to the ground-truth flow on valid points, and cross-entropy of the mask logits
    against instance slots: background 0, the frame's instances 1..C−1 in id order
    (wrapping when there are more instances than slots)."""
    gt = torch.as_tensor(s.gt_flow, device=device)
    valid = torch.as_tensor(s.gt_valid, device=device)
    epe = torch.linalg.vector_norm(flow - gt, dim=1)[valid].mean()
    inst = torch.as_tensor(s.gt_instance if s.gt_instance is not None else 0, device=device)
    ids, slot = torch.unique(inst, return_inverse=True)
    c = logits.shape[1]
    target = torch.where(inst > 0, 1 + (slot - int(ids[0] == 0)) % (c - 1), 0)
    return {"epe": epe, "mask_ce": F.cross_entropy(logits, target.long())}


def train(
    cfg: TrainConfig,
    data: Path,
    run_dir: Path,
    resume: bool = False,
    device: str | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    message: Callable[[str], None] | None = None,
    on_step: Callable[[int, SemanticFlowNet], None] | None = None,
) -> TrainResult:
    """Train per ``cfg`` on the scenes in ``data`` into ``run_dir``.

    ``progress(step, steps, logs)`` gets every step's loss terms; ``on_step(step, model)``
    (rank 0 only) may look at the model after the step, e.g. a live view predicting a
    validation frame; it must leave the model as it found it.
    """
    rank, world = _dist()
    device = device or (
        f"cuda:{rank % torch.cuda.device_count()}" if torch.cuda.is_available() else "cpu"
    )
    run_dir = Path(run_dir)
    cfg_path = run_dir / "config.json"
    last = run_dir / "last.pt"
    start = 0
    if resume:
        if not last.is_file():
            raise InputError(last, "nothing to resume (no last.pt in the run folder)")
        state = load_checkpoint(last, preset=cfg.preset)
        if state["config_digest"] != cfg.digest():
            raise InputError(cfg_path, "the run was made with another config; resume with it")
        start = state["step"]
    elif last.exists():
        raise InputError(run_dir, "already holds a run; use --resume or another --out")

    scenes = scene_files(Path(data))
    labels = prepare_labels(scenes, cfg.coarse, run_dir / "labels", message) if rank == 0 else []
    if world > 1:  # the other ranks wait for rank 0's labels, then reuse them
        dist.barrier()
        labels = labels or prepare_labels(scenes, cfg.coarse, run_dir / "labels")
    dataset = TrainingPairs(scenes, labels, cfg)

    torch.use_deterministic_algorithms(cfg.deterministic, warn_only=True)
    torch.manual_seed(cfg.seed)
    model = SemanticFlowNet(cfg.model).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if resume:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    if rank == 0:
        with atomic_path(cfg_path) as tmp:
            tmp.write_text(json.dumps(cfg.to_dict(), indent=2, sort_keys=True) + "\n")
        _truncate_metrics(run_dir / "metrics.jsonl", start)

    loss_value = float("nan")
    for step in range(start, cfg.steps):
        t0 = time.perf_counter()
        first = step * cfg.batch_size * world + rank * cfg.batch_size
        samples = [
            dataset[sample_index(cfg.seed, first + j, len(dataset))] for j in range(cfg.batch_size)
        ]
        mb, inputs = pack(samples, device)
        out = net(mb)
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step * 101 + rank)
        logs: dict[str, float] = {}
        losses, offset = [], 0
        for s, x in zip(samples, inputs, strict=True):
            n = len(s.pc0)
            flow, logits = out.flow[offset : offset + n], out.logits[offset : offset + n]
            offset += n
            if cfg.supervised:
                terms = supervised_terms(logits, flow, s, device)
                losses.append(sum(terms.values()))
                values = {k: v.detach().item() for k, v in terms.items()}
            else:
                terms = loss_terms(x, flow, logits, cfg.loss, gen)
                losses.append(total(terms, cfg.loss))
                values = {k: t.value.detach().item() for k, t in terms.items()}
            for k, v in values.items():
                logs[k] = logs.get(k, 0.0) + v / len(samples)
        loss = torch.stack(losses).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        loss_value = loss.detach().item()
        logs = {"step": step + 1, "total": loss_value, **logs, "seconds": time.perf_counter() - t0}
        if rank == 0:
            if (step + 1) % cfg.log_every == 0:
                with open(run_dir / "metrics.jsonl", "a") as f:
                    f.write(json.dumps(logs) + "\n")
            if (step + 1) % cfg.checkpoint_every == 0 or step + 1 == cfg.steps:
                save_checkpoint(run_dir / f"ckpt_{step + 1:06d}.pt", cfg, step + 1, model, opt)
                save_checkpoint(last, cfg, step + 1, model, opt)
        if progress:
            progress(step + 1, cfg.steps, logs)
        if on_step and rank == 0:
            on_step(step + 1, model)

    identical = _ranks_agree(model) if world > 1 else None
    if rank == 0:
        with atomic_path(run_dir / "summary.json") as tmp:
            tmp.write_text(
                json.dumps(
                    {
                        "steps": cfg.steps,
                        "final_loss": loss_value,
                        "world_size": world,
                        "ddp_identical": identical,
                    }
                )
                + "\n"
            )
    if world > 1:
        dist.destroy_process_group()
    return TrainResult(cfg.steps, loss_value, run_dir, identical)


def _truncate_metrics(path: Path, step: int) -> None:
    """On resume, drop curve lines past the checkpoint so the curve has no duplicates."""
    if not path.exists():
        return
    keep = [ln for ln in path.read_text().splitlines() if ln and json.loads(ln)["step"] <= step]
    with atomic_path(path) as tmp:
        tmp.write_text("".join(ln + "\n" for ln in keep))


def _ranks_agree(model: torch.nn.Module) -> bool:
    blob = b"".join(p.detach().cpu().numpy().tobytes() for p in model.parameters())
    digest = torch.tensor(list(hashlib.sha256(blob).digest()), dtype=torch.uint8)
    gathered = [torch.zeros_like(digest) for _ in range(dist.get_world_size())]
    dist.all_gather(gathered, digest)
    return all(torch.equal(g, gathered[0]) for g in gathered)

"""Training: resume is bit-identical, runs refuse bad states, supervised mode trains."""

import dataclasses
import hashlib
import json
import shutil
import warnings

import pytest
import torch

from semanticflow_core.errors import InputError
from semanticflow_core.losses.config import PRESETS as LOSSES
from semanticflow_core.train.checkpoint import load_checkpoint, load_model
from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.loop import PairStream, sample_index, train

FAST = dataclasses.replace(
    PRESETS["tiny"],
    steps=4,
    batch_size=1,
    checkpoint_every=2,
    loss=dataclasses.replace(LOSSES["full"], dom_points=512),
)


@pytest.fixture(scope="module")
def data(sim_scene, tmp_path_factory):
    d = tmp_path_factory.mktemp("train_data")
    shutil.copy(sim_scene, d / "scene.h5")
    return d


def _run(cfg, data, out, resume=False):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return train(cfg, data, out, resume=resume)


def test_resume_continues_bit_identically(data, tmp_path):
    straight = tmp_path / "straight"
    _run(FAST, data, straight)
    split = tmp_path / "split"

    def interrupt(step, total, logs):
        if step == 2:
            raise KeyboardInterrupt  # Ctrl-C right after the step-2 checkpoint

    with pytest.raises(KeyboardInterrupt), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train(FAST, data, split, progress=interrupt)
    assert load_checkpoint(split / "last.pt")["step"] == 2
    _run(FAST, data, split, resume=True)
    a = load_checkpoint(straight / "last.pt")["model"]
    b = load_checkpoint(split / "last.pt")["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    steps = [
        json.loads(line)["step"] for line in (split / "metrics.jsonl").read_text().splitlines()
    ]
    assert steps == [1, 2, 3, 4]  # no duplicates in the curve after resume
    line = json.loads((split / "metrics.jsonl").read_text().splitlines()[-1])
    assert {"total", "chamfer", "bf", "rigid", "smc", "dom"} <= set(line)
    assert (split / "ckpt_000002.pt").exists() and (split / "ckpt_000004.pt").exists()
    other = dataclasses.replace(FAST, lr=1e-4)
    with pytest.raises(InputError, match="another config"):
        _run(other, data, split, resume=True)


def test_a_run_saved_before_a_config_field_existed_resumes(data, tmp_path):
    # A run made before ModelConfig.correlation_radius existed: its checkpoint's config
    # (and the digest of it) hold no such key. It resumes under today's config, which
    # reads the missing field back at its value.
    cfg = dataclasses.replace(FAST, model=dataclasses.replace(FAST.model, correlation_radius=0))
    out = tmp_path / "old"

    def interrupt(step, total, logs):
        if step == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train(cfg, data, out, progress=interrupt)
    state = torch.load(out / "last.pt", weights_only=False)
    for key in ("correlation_radius", "correlation_dim"):
        del state["config"]["model"][key]
    blob = json.dumps(state["config"], sort_keys=True).encode()
    state["config_digest"] = hashlib.sha256(blob).hexdigest()[:16]  # as it was written then
    torch.save(state, out / "last.pt")
    _run(cfg, data, out, resume=True)
    assert load_checkpoint(out / "last.pt")["step"] == FAST.steps


def test_runs_refuse_bad_states(data, tmp_path):
    with pytest.raises(InputError, match="nothing to resume"):
        _run(FAST, data, tmp_path / "empty", resume=True)
    out = tmp_path / "run"
    _run(dataclasses.replace(FAST, steps=1), data, out)
    with pytest.raises(InputError, match="already holds a run"):
        _run(FAST, data, out)
    with pytest.raises(InputError, match="from preset 'tiny', not 'paper'"):
        load_model(out / "last.pt", preset="paper")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        load_checkpoint(bad)
    torch.save({"format": "something else"}, bad)
    with pytest.raises(InputError, match="not a SemanticFlow checkpoint"):
        load_checkpoint(bad)
    # Labels were computed into the run folder, not beside the scene.
    assert (out / "labels" / "scene.labels.h5").exists()
    assert not (data / "scene.labels.h5").exists()


def test_supervised_mode(data, tmp_path):
    cfg = dataclasses.replace(FAST, preset="tiny_sup", supervised=True, steps=2)
    res = _run(cfg, data, tmp_path / "sup")
    line = json.loads((tmp_path / "sup" / "metrics.jsonl").read_text().splitlines()[-1])
    assert set(line) >= {"epe", "mask_ce"} and res.final_loss > 0


def test_init_starts_from_another_runs_weights(data, tmp_path):
    # The supervised upper bound started from self-supervised weights: with a learning
    # rate too small to move them, the run ends where the init was, and a run without
    # init (another seed's random weights) does not.
    first = tmp_path / "self"
    _run(dataclasses.replace(FAST, steps=1, seed=3), data, first)
    sup = dataclasses.replace(
        FAST, preset="tiny_sup", supervised=True, steps=1, lr=1e-7, warmup_steps=0
    )
    _run(dataclasses.replace(sup, init=str(first / "last.pt")), data, tmp_path / "a")
    _run(sup, data, tmp_path / "b")
    start = load_checkpoint(first / "last.pt")["model"]
    a = load_checkpoint(tmp_path / "a" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "b" / "last.pt")["model"]
    gap = max((a[k].float() - start[k].float()).abs().max().item() for k in start)
    assert gap < 1e-5
    assert max((b[k].float() - start[k].float()).abs().max().item() for k in start) > 0.01
    other = dataclasses.replace(FAST, model=dataclasses.replace(FAST.model, hidden_dim=8))
    with pytest.raises(InputError, match="its network is not the one"):
        _run(dataclasses.replace(other, init=str(first / "last.pt")), data, tmp_path / "c")
    assert not (tmp_path / "c" / "labels").exists()  # refused before any work


def test_data_order_is_a_function_of_seed_and_position():
    order = [sample_index(7, g, 5) for g in range(10)]
    assert sorted(order[:5]) == [0, 1, 2, 3, 4] and sorted(order[5:]) == [0, 1, 2, 3, 4]
    assert order == [sample_index(7, g, 5) for g in range(10)]


def test_sources_get_their_shares_however_many_pairs_they_hold():
    # 95 simulated pairs (source 0) and 5 real ones (source 1): pooled, the real ones
    # would be 5 % of the stream; with shares 0.7 / 0.3 they are 30 %
    sources = [0] * 95 + [1] * 5
    stream = PairStream(3, sources, (0.7, 0.3))
    picks = [stream(g) for g in range(4000)]
    real = [k for k in picks if sources[k] == 1]
    assert abs(len(real) / len(picks) - 0.3) < 0.03
    assert sorted(set(real)) == [95, 96, 97, 98, 99]  # every real pair, nothing else
    assert picks == [PairStream(3, sources, (0.7, 0.3))(g) for g in range(4000)]  # resumable
    pooled = PairStream(3, sources)
    assert [pooled(g) for g in range(20)] == [sample_index(3, g, 100) for g in range(20)]
    # a share on a source with no pairs goes to the others
    assert {sources[PairStream(3, [0] * 10, (0.5, 0.5))(g)] for g in range(50)} == {0}
    with pytest.raises(InputError, match="shares must be >= 0"):
        dataclasses.replace(FAST, data_shares=(1.0, -0.5))


def test_validation_lines_and_best_checkpoint(data, tmp_path):
    cfg = dataclasses.replace(FAST, val_every=2, val_pairs=1, select_by="three_way")
    out = tmp_path / "val"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train(cfg, data, out, val_data=data)
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    val = [r for r in rows if r.get("split") == "val"]
    assert [r["step"] for r in val] == [2, 4]
    assert {"val/three_way", "val/fd", "val/dynamic_iou", "val/pq", "val/f1"} <= set(val[0])
    assert all(0 < r["val/three_way"] < 5 for r in val)
    best = min(val, key=lambda r: r["val/three_way"])
    assert load_checkpoint(out / "best.pt")["step"] == best["step"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["best"] == {"val/three_way": best["val/three_way"]}
    # The score is bench's: the best checkpoint, re-scored, gives the same 3-way EPE.
    from semanticflow_core.train.validate import validate

    model, tcfg, _ = load_model(out / "best.pt")
    assert validate(model, cfg, [data / "scene.h5"])["val/three_way"] == pytest.approx(
        best["val/three_way"], rel=1e-6
    )
    with pytest.raises(InputError, match="select_by"):
        dataclasses.replace(cfg, select_by="pq")
    # Selection after training scores the saved ckpt_*.pt the same way: on the same
    # scenes it reproduces the validation lines and picks the same step as best.pt.
    from semanticflow_core.train.select import candidates, select_checkpoint

    paths = candidates([out])
    assert [p.name for p in paths] == ["ckpt_000002.pt", "ckpt_000004.pt"]
    sel = select_checkpoint(paths, [data / "scene.h5"], "three_way", pairs=1)
    for row, c in zip(val, sel.candidates, strict=True):
        assert c.step == row["step"]
        assert c.scores["val/three_way"] == pytest.approx(row["val/three_way"], rel=1e-6)
    assert sel.best.step == best["step"]
    fd = select_checkpoint(paths, [data / "scene.h5"], "fd", pairs=1)
    assert fd.best.step == min(val, key=lambda r: r["val/fd"])["step"]
    with pytest.raises(InputError, match="unknown 'pq'"):
        select_checkpoint(paths, [data / "scene.h5"], "pq")
    with pytest.raises(InputError, match="without periodic checkpoints"):
        candidates([data])


def test_distinct_names_keep_unique_names_and_tell_folders_apart(tmp_path):
    from semanticflow_core.data.scene import distinct_names

    a, b = tmp_path / "default" / "scene_000.h5", tmp_path / "varied" / "scene_000.h5"
    c = tmp_path / "varied" / "scene_001.h5"
    assert distinct_names([a, c]) == ["scene_000.h5", "scene_001.h5"]
    assert distinct_names([a, b, c]) == [
        "default_scene_000.h5",
        "varied_scene_000.h5",
        "scene_001.h5",
    ]
    twin = tmp_path / "x" / "default" / "scene_000.h5"  # the same folder name twice
    assert distinct_names([a, twin]) == ["0000_scene_000.h5", "0001_scene_000.h5"]


def test_two_folders_with_same_named_scenes_train_apart(sim_scene, sim_scene_noiseless, tmp_path):
    """Two folders' scene.h5 pool into one run: each keeps its own labels and cached
    pairs (keyed by name, they once overwrote each other); a scene given twice is refused."""
    import numpy as np

    from semanticflow_core.train.data import TrainingPairs
    from semanticflow_core.train.pair_cache import cache_folder

    folders = [tmp_path / "a", tmp_path / "b"]
    for d, src in zip(folders, (sim_scene, sim_scene_noiseless), strict=True):
        d.mkdir()
        shutil.copy(src, d / "scene.h5")
    one = dataclasses.replace(FAST, steps=1, checkpoint_every=1)
    _run(one, folders, tmp_path / "run")
    labels = sorted(p.name for p in (tmp_path / "run" / "labels").iterdir())
    assert labels == ["a_scene.labels.h5", "b_scene.labels.h5"]
    scenes = [d / "scene.h5" for d in folders]
    lab = [tmp_path / "run" / "labels" / n for n in labels]
    pairs = TrainingPairs(scenes, lab, one)
    cache = cache_folder(tmp_path / "run", one, pairs.scenes)
    assert len(list(cache.glob("*.npz"))) == len(pairs)
    last = len(pairs) - 1  # a pair of b's scene: its cached entry is b's, not a's
    pairs.cache = cache
    assert pairs.cached_path(last, cache).name.startswith("b_scene")
    np.testing.assert_array_equal(pairs[last].pc0, pairs.compute(last).pc0)
    with pytest.raises(InputError, match="given twice"):
        _run(one, [folders[0], folders[0] / "scene.h5"], tmp_path / "twice")

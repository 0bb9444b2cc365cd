"""Studies and ``eidmrc ensemble|study``: no lost data, bad input refused by name (review 13k).

Each test checks against the truth on disk (the bytes of an earlier result after a
refused or failed command) or the exact error type, argument and exit status.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from eidmrc_toolbox.cli import main
from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.studies import (
    CheckpointFolder,
    PlantUncertainty,
    TaskError,
    parameter_sweep,
    robustness_study,
    run_ensemble,
    sample_perturbation,
)

EX = f18(t_final=0.2)
G = EX.paper_gains
ENS = dict(dt=1e-3, n_paths=2, block_size=1, seed=3)
ROB = dict(dt=1e-3, n_samples=2, block_size=1, seed=1)

STUDY = """
[study]
kind = "robustness"
example = "f18"
gains = "paper"
seed = 1
n_samples = 2
block_size = 1
windows = [[0.1, 0.2]]
t_final = 0.2
dt = 1e-3

[uncertainty]
period = 0.01
"""

ENSEMBLE = "ensemble --example f18 --gains paper --paths 2 --block-size 1 --dt 1e-3 "
ENSEMBLE += "--t-final 0.2 --seed 3 --windows 0.1,0.2"


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _siblings(folder):
    return sorted(p.name for p in folder.parent.iterdir() if p.name != folder.name)


def _simulate_result(tmp_path):
    out = tmp_path / "sim"
    args = "simulate --example f18 --gains paper --t-final 0.2 --dt 1e-3 -q --out"
    assert main([*args.split(), str(out)]) == 0
    return out


def _study_file(tmp_path, text=STUDY, name="study.toml"):
    file = tmp_path / name
    file.write_text(text)
    return file


def _err(capsys):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error" not in err, err
    return err


# ------------------------------------------------------------- 1: outputs --
def test_study_and_ensemble_refuse_an_existing_out_and_leave_it_untouched(tmp_path, capsys):
    sim = _simulate_result(tmp_path)
    before = _snapshot(sim)
    file = _study_file(tmp_path)
    assert main([*ENSEMBLE.split(), "--out", str(sim)]) == 2
    assert "--force" in _err(capsys)
    assert main(["study", str(file), "--out", str(sim)]) == 2
    assert "--resume" in _err(capsys)
    assert main(["study", str(file), "--out", str(sim), "--resume"]) == 2  # holds no run
    assert "no blocks/manifest.json" in _err(capsys)
    assert _snapshot(sim) == before
    assert main(["study", str(file), "--out", str(sim), "--resume", "--force"]) == 2  # usage
    assert _snapshot(sim) == before


def test_force_replaces_only_after_success(tmp_path, capsys):
    sim = _simulate_result(tmp_path)
    before = _snapshot(sim)
    bad = _study_file(tmp_path, STUDY.replace("[[0.1, 0.2]]", "[[5.0, 6.0]]"), "bad.toml")
    assert main(["study", str(bad), "--out", str(sim), "--force"]) == 2  # fails in the run
    assert _snapshot(sim) == before and _siblings(sim) == ["bad.toml"]
    file = _study_file(tmp_path)
    assert main(["study", str(file), "--out", str(sim), "--force"]) == 0
    names = {str(p) for p in _snapshot(sim)}
    assert "simulation.npz" not in names and {"summary.json", "robustness.png"} <= names
    assert _siblings(sim) == ["bad.toml", "study.toml"]
    assert main([*ENSEMBLE.split(), "--out", str(sim), "--force"]) == 0
    assert "statistics.npz" in {str(p) for p in _snapshot(sim)}
    assert "robustness.png" not in {str(p) for p in _snapshot(sim)}


def test_outputs_are_written_atomically(tmp_path, monkeypatch):
    out = tmp_path / "ens"
    assert main([*ENSEMBLE.split(), "--out", str(out)]) == 0
    before = _snapshot(out)
    (out / "blocks" / "block_00001.npz").unlink()

    def broken_savez(file, **arrays):
        file.write(b"half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", broken_savez)
    assert main([*ENSEMBLE.split(), "--out", str(out), "--resume"]) == 2
    after = _snapshot(out)
    for name in ("statistics.npz", "summary.json"):
        assert after[Path(name)] == before[Path(name)]
    assert not [p for p in out.iterdir() if p.name.endswith(".partial")]


# -------------------------------------------------- 2: booleans are bools --
@pytest.mark.parametrize("name", ["eid", "simulate_stable"])
def test_robustness_flags_must_be_bools(name):
    with pytest.raises(InputError, match=f"{name} must be a bool") as info:
        robustness_study(EX, G, PlantUncertainty(period=0.01), **ROB, **{name: "no"})
    assert info.value.argument == name


# ------------------------------------------------ 3: checkpoint integrity --
def test_a_block_of_another_run_is_refused_on_resume(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    run_ensemble(EX, G, checkpoint=a, **ENS)
    run_ensemble(EX, G, checkpoint=b, **{**ENS, "seed": 4})
    shutil.copy(b / "block_00001.npz", a / "block_00001.npz")
    with pytest.raises(InputError, match=r"block_00001.npz in .* another run") as info:
        run_ensemble(EX, G, checkpoint=a, resume=True, **ENS)
    assert info.value.argument == "checkpoint"
    shutil.copy(a / "block_00000.npz", a / "block_00001.npz")  # renamed: another block
    with pytest.raises(InputError, match="block 0, not block 1"):
        run_ensemble(EX, G, checkpoint=a, resume=True, **ENS)


def _pickled_npz(path):
    np.savez(path, x=np.array([object()], dtype=object))


def _npy(path):
    with path.open("wb") as f:
        np.save(f, np.ones(3))


@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p.write_bytes(b"garbage" * 10),
        lambda p: p.write_bytes(p.read_bytes()[:100]),
        lambda p: p.write_bytes(b""),
        _pickled_npz,
        _npy,
    ],
    ids=["garbage", "truncated", "empty", "pickled", "npy"],
)
def test_a_corrupt_block_is_named(tmp_path, damage):
    run_ensemble(EX, G, checkpoint=tmp_path, **ENS)
    damage(tmp_path / "block_00001.npz")
    with pytest.raises(InputError, match=r"block_00001.npz in .* is corrupt.*delete it") as info:
        run_ensemble(EX, G, checkpoint=tmp_path, resume=True, **ENS)
    assert info.value.argument == "checkpoint"


@pytest.mark.parametrize("text", ["[1, 2]", "null", "{", "\xff"])
def test_a_corrupt_manifest_is_named(tmp_path, text):
    run_ensemble(EX, G, checkpoint=tmp_path, **ENS)
    (tmp_path / "manifest.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(InputError, match=r"manifest.json in .* corrupt"):
        run_ensemble(EX, G, checkpoint=tmp_path, resume=True, **ENS)


# ---------------------------------------------------- 4: relative paths --
def test_study_file_names_are_relative_to_the_study_file(tmp_path, monkeypatch):
    where = tmp_path / "study"
    where.mkdir()
    (where / "f18.toml").write_text(_example_config())
    (where / "g.json").write_text(json.dumps({"gains": G.as_dict()}))
    text = STUDY.replace('example = "f18"', 'scenario = "f18.toml"')
    file = _study_file(where, text.replace('"paper"', '"g.json"'))
    monkeypatch.chdir(tmp_path)  # not the study's folder
    assert main(["study", str(file.relative_to(tmp_path)), "--out", "o"]) == 0


def _example_config():
    from eidmrc_toolbox.config import scenario_to_toml

    ex = f18()
    return scenario_to_toml(ex, ex.paper_parameters.as_kwargs())


# ---------------------------------------------- 5: bounded normal deltas --
@pytest.mark.parametrize("name", ["actuator", "period", "disturbance"])
def test_normal_deltas_of_bounded_parameters_stay_in_minus_one_one(name):
    with pytest.raises(InputError, match="below 1") as info:
        PlantUncertainty(distribution="normal", **{name: 1.0})
    assert info.value.argument == name
    u = PlantUncertainty(distribution="normal", **{name: 0.6})  # P(|N| >= 1) = 9.6 %
    draws = np.concatenate(
        [sample_perturbation(u, EX, np.random.SeedSequence(i))[name] for i in range(200)]
    )
    assert np.all(np.abs(draws) < 1) and draws.std() > 0.4
    u = PlantUncertainty(distribution="normal", A=5.0)  # unbounded: untouched
    assert np.abs(sample_perturbation(u, EX, np.random.SeedSequence(0))["A"]).max() > 1


# -------------------------------------------------------- 6: strict JSON --
def _strict(text):
    def refuse(constant):
        raise AssertionError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_summaries_are_strict_json(tmp_path):
    res = robustness_study(EX, G, PlantUncertainty(A=5.0, distribution="normal"), **ROB)
    assert not np.isfinite(res.cost).all() or np.isnan(res.abscissa).any()
    json.dumps(res.summary(), allow_nan=False)
    file = _study_file(tmp_path)
    assert main(["study", str(file), "--out", str(tmp_path / "o")]) == 0
    summary = _strict((tmp_path / "o" / "summary.json").read_text())
    assert summary["worst"][0]["abscissa"] == "nan"  # certified for every delay


# ------------------------------------------------------ 7: study files --
@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        ("n_samples = 2", "n_paths = 2", "n_paths"),
        ('kind = "robustness"', 'kind = "ensemble"', "n_samples"),
        ("windows = [[0.1, 0.2]]", "windows = 5", "windows"),
        ('example = "f18"', "scenario = 3", "scenario"),
        ('gains = "paper"', "gains = 3", "gains"),
        ("[uncertainty]\nperiod = 0.01", "uncertainty = 3", "uncertainty"),
        ("period = 0.01", "perod = 0.01", "perod"),
        ("period = 0.01", "disturbances = []", "disturbances"),
        ('example = "f18"', 'scenario = "f18.toml"', "gains = 'paper' needs example"),
        ('kind = "robustness"', "kind = 3", "kind"),
    ],
)
def test_bad_study_keys_are_named(tmp_path, capsys, old, new, named):
    assert old in STUDY
    file = _study_file(tmp_path, STUDY.replace(old, new))
    if "f18.toml" in new:
        (tmp_path / "f18.toml").write_text(_example_config())
    assert main(["study", str(file), "--out", str(tmp_path / "o")]) == 2
    assert named in _err(capsys)
    assert not (tmp_path / "o").exists()


def test_ensemble_study_with_its_own_keys_runs(tmp_path):
    text = STUDY.replace('"robustness"', '"ensemble"').replace("n_samples", "n_paths")
    file = _study_file(tmp_path, text.split("[uncertainty]")[0])
    assert main(["study", str(file), "--out", str(tmp_path / "o")]) == 0


def test_a_non_utf8_study_file_is_named(tmp_path, capsys):
    file = tmp_path / "s.toml"
    file.write_bytes(STUDY.encode() + b"# \xff\n")
    assert main(["study", str(file), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read study file" in _err(capsys)


# --------------------------------------------------------- 8: study APIs --
@pytest.mark.parametrize(
    ("kw", "argument"),
    [
        (dict(fields=None), "fields"),
        (dict(fields=3), "fields"),
        (dict(window_fields=[3]), "window_fields"),
        (dict(checkpoint=5), "checkpoint"),
        (dict(progress=5), "progress"),
    ],
)
def test_run_ensemble_names_bad_arguments(kw, argument):
    with pytest.raises(InputError) as info:
        run_ensemble(EX, G, **ENS, **kw)
    assert info.value.argument == argument


def test_robustness_validates_progress_before_writing(tmp_path):
    with pytest.raises(InputError) as info:
        robustness_study(EX, G, PlantUncertainty(), progress=5, checkpoint=tmp_path / "c", **ROB)
    assert info.value.argument == "progress" and not (tmp_path / "c").exists()


def test_numpy_integers_are_accepted_as_block_sizes():
    a = run_ensemble(EX, G, **{**ENS, "block_size": np.int64(1)})
    b = run_ensemble(EX, G, **ENS)
    assert np.array_equal(a.mean["e"], b.mean["e"])


def _divide(shared, x):
    return shared / x


@pytest.mark.parametrize("values", [(x for x in [1, 2]), 3, None, {1: 2}, np.array(1.0)])
def test_parameter_sweep_needs_a_sequence(values):
    with pytest.raises(InputError) as info:
        parameter_sweep(pow, values, context=2)
    assert info.value.argument == "values"


def test_a_failing_task_is_a_task_error_on_every_executor():
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        for executor in (None, pool):
            with pytest.raises(TaskError, match="ZeroDivisionError") as info:
                parameter_sweep(_divide, [1, 0], context=1.0, executor=executor)
            assert isinstance(info.value.__cause__, ZeroDivisionError)
    assert parameter_sweep(pow, np.array([1, 2]), context=2) == [2, 4]


@pytest.mark.parametrize(
    ("args", "argument"),
    [
        (({"fingerprint": "x"}, "x"), "n_blocks"),
        (({"fingerprint": "x"}, 0), "n_blocks"),
        ((None, 2), "manifest"),
        (({}, 2), "manifest"),
        (({"fingerprint": "x", "a": object()}, 2), "manifest"),
    ],
)
def test_checkpoint_folder_arguments(tmp_path, args, argument):
    with pytest.raises(InputError) as info:
        CheckpointFolder(tmp_path / "c", *args)
    assert info.value.argument == argument and not (tmp_path / "c").exists()


def test_checkpoint_manifest_with_nan_resumes(tmp_path):
    CheckpointFolder(tmp_path, {"fingerprint": "x", "v": float("nan")}, 2)
    _strict((tmp_path / "manifest.json").read_text())
    CheckpointFolder(tmp_path, {"fingerprint": "x", "v": float("nan")}, 2, resume=True)


# -------------------------------------------------- 9: scheduler, seeds --
def test_an_unreachable_scheduler_leaves_nothing(tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")

    class Unreachable(distributed.Client):
        def __init__(self, address, **kw):
            raise OSError(f"Timed out trying to connect to {address}")

    monkeypatch.setattr(distributed, "Client", Unreachable)
    file = _study_file(tmp_path)
    out = tmp_path / "o"
    args = ["study", str(file), "--out", str(out), "--scheduler", "tcp://10.255.0.1:8786"]
    assert main(args) == 2
    assert "Dask scheduler" in _err(capsys)
    assert not out.exists()
    assert main(args) == 2  # refused for the same reason, not "already holds a run"
    assert "Dask scheduler" in _err(capsys)
    with pytest.raises(InputError) as info:
        run_ensemble(EX, G, executor=42, checkpoint=tmp_path / "c", **ENS)
    assert info.value.argument == "executor" and not (tmp_path / "c").exists()


def test_a_study_without_seed_can_be_resumed(tmp_path):
    file = _study_file(tmp_path, STUDY.replace("seed = 1\n", ""))
    out = tmp_path / "o"
    assert main(["study", str(file), "--out", str(out)]) == 0
    first = (out / "summary.json").read_text()
    (out / "blocks" / "block_00001.npz").unlink()
    assert main(["study", str(file), "--out", str(out), "--resume"]) == 0
    assert (out / "summary.json").read_text() == first
    with pytest.raises(InputError, match="pass seed="):  # the API says how
        robustness_study(
            EX,
            G,
            PlantUncertainty(period=0.01),
            windows=[(0.1, 0.2)],
            checkpoint=out / "blocks",
            resume=True,
            **{**ROB, "seed": None},
        )


# ---------------------------------------------------- 10: --out . --force --
@pytest.mark.parametrize("command", ["simulate", "check", "reproduce", "study"])
def test_force_refuses_the_current_folder_and_its_parents(tmp_path, monkeypatch, capsys, command):
    here = tmp_path / "a" / "b"
    here.mkdir(parents=True)
    (here / "keep.txt").write_text("keep")
    monkeypatch.chdir(here)
    _study_file(tmp_path)
    args = {
        "simulate": ["simulate", "--example", "f18", "--gains", "paper"],
        "check": ["check", "--example", "f18", "--quick"],
        "reproduce": ["reproduce", "f18", "--quick"],
        "study": ["study", str(tmp_path / "study.toml")],
    }[command]
    for out in (".", "..", str(tmp_path)):
        before = _snapshot(tmp_path)
        assert main([*args, "--out", out, "--force"]) == 2
        assert "current folder" in _err(capsys)
        assert _snapshot(tmp_path) == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "study.toml"]


def test_a_failed_block_write_leaves_no_file_and_the_earlier_block(tmp_path, monkeypatch):
    """save() writes through a unique temporary name: a failing writer leaves neither a
    partial block nor a temporary file, and an earlier copy of the block stays."""
    from eidmrc_toolbox.studies.checkpoint import CheckpointFolder

    folder = CheckpointFolder(tmp_path / "ck", {"fingerprint": "f1", "kind": "t"}, 2)
    folder.save(0, {"x": np.arange(3.0)})
    before = (tmp_path / "ck" / "block_00000.npz").read_bytes()

    def broken_savez(file, **arrays):
        file.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        folder.save(0, {"x": np.arange(4.0)})
    assert (tmp_path / "ck" / "block_00000.npz").read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == [
        "block_00000.npz",
        "manifest.json",
    ]

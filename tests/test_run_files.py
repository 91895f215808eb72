"""Nothing lost and no traceback on bad disks, damaged run files and extreme values.

Each test reproduces a case that, before the fix, ended in a traceback, passed silently or changed a
good run. One tiny finished run is trained once per module and copied for each test that damages it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from omegaconf import OmegaConf

from phev_marl import cycles
from phev_marl._io import RunFileError, check_output
from phev_marl.cli import main as cli_main
from phev_marl.control import ExportedPolicy
from phev_marl.control import cli as control_cli
from phev_marl.control.exported import SHA_KEY, ExportFileError, arrays_sha256
from phev_marl.train import policy
from phev_marl.train.cli import train_main
from phev_marl.train.config import ConfigError, default_config, validate
from phev_marl.train.integrity import INTEGRITY_KEY, with_integrity
from phev_marl.train.policy import CheckpointError, checkpoint_path, read_checkpoint
from phev_marl.train.trainer import Trainer, TrainerError
from tiny_runs import SMOKE
from test_reliability import micro_cfg


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A finished micro run (2 episodes of 20 steps) with its replay buffer."""
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("finished") / "run"
    Trainer(micro_cfg(**{"trainer.episodes": 2}), run).train()
    return run


@pytest.fixture()
def run(finished_run, tmp_path) -> Path:
    """A copy of the finished run, free to damage."""
    return Path(shutil.copytree(finished_run, tmp_path / "run"))


def _digest(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _must_not_run(*args, **kwargs):  # noqa: ANN002, ANN003
    raise AssertionError("work started before the output was checked")


def _one_line_error(capsys, *names: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and "HYDRA_FULL_ERROR" not in err, err
    for name in names:
        assert name in err, (name, err)
    return err


def _unwritable_dir(tmp_path: Path) -> Path:
    """A folder this process cannot write in: chmod for a normal user; root ignores permissions, so a
    folder of the kernel's file system that refuses new files, where there is one."""
    if os.geteuid() != 0:
        d = tmp_path / "read_only"
        d.mkdir()
        d.chmod(0o500)
        return d
    d = Path("/sys/kernel")
    try:
        (d / ".phev_marl_probe").touch()
    except OSError:
        return d
    pytest.skip("running as root without a folder that refuses writes")


# -- 1. outputs that cannot be written: refused before any work, one line, exit 2 --------------------


def test_check_output_refuses_folders_files_in_the_way_and_run_files(tmp_path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(ValueError, match=r"is an existing folder"):
        check_output(tmp_path, "out")
    with pytest.raises(ValueError, match=r"lies under .*a_file.*which is a file"):
        check_output(a_file / "p.npz", "out")
    with pytest.raises(ValueError, match=r"hydra.run.dir=.* is a file, not a folder"):
        check_output(a_file, "hydra.run.dir", folder=True, create=False)
    with pytest.raises(ValueError, match=r"would write over .*config.yaml"):
        check_output(tmp_path / "run" / "config.yaml", "out", protected=[tmp_path / "run" / "config.yaml"])
    assert check_output(tmp_path / "new" / "x.json", "out") == tmp_path / "new" / "x.json"
    assert not check_output(tmp_path / "later" / "run", "hydra.run.dir", folder=True, create=False).exists()


def test_unwritable_outputs_are_refused_before_any_work(run, tmp_path, monkeypatch, capsys) -> None:
    ro = _unwritable_dir(tmp_path)
    monkeypatch.setattr(policy, "evaluate_run", _must_not_run)
    monkeypatch.setattr(control_cli, "solve_dp", _must_not_run)
    assert cli_main(["evaluate", f"run_dir={run}", "cycle=udds", f"out={ro}/e.json"]) == 2
    _one_line_error(capsys, "out=", "cannot write in")
    assert cli_main(["export", f"run_dir={run}", "format=numpy", f"out={ro}/p.npz"]) == 2
    _one_line_error(capsys, "cannot write in")
    assert cli_main(["dp", "cycle=udds", "initial_soc=0.5", f"out={ro}"]) == 2
    _one_line_error(capsys, "cannot write in")
    assert cli_main(["compare", "methods=rule", "cycles=udds", "initial_socs=0.28", f"out={ro}"]) == 2
    _one_line_error(capsys, "cannot write in")
    assert train_main([*SMOKE, f"hydra.run.dir={ro}/r"]) == 2
    _one_line_error(capsys, "hydra.run.dir", "cannot write in")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"overrides": {"task": ["seed=0"]}}}))
    shutil.copytree(run, sweep / "0")
    (sweep / "0" / ".hydra").mkdir(exist_ok=True)
    (sweep / "0" / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["seed=0"]))
    assert cli_main(["report", f"sweep_dir={sweep}", f"out={ro}", "figures=false"]) == 2
    _one_line_error(capsys, "cannot write in")


def test_an_output_that_is_a_folder_or_lies_under_a_file_is_refused(run, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(policy, "evaluate_run", _must_not_run)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    (tmp_path / "d.npz").mkdir()
    assert cli_main(["evaluate", f"run_dir={run}", "cycle=udds", f"out={tmp_path}"]) == 2
    _one_line_error(capsys, "is an existing folder")
    assert cli_main(["export", f"run_dir={run}", "format=numpy", f"out={tmp_path / 'd.npz'}"]) == 2
    _one_line_error(capsys, "is an existing folder")
    assert cli_main(["export", f"run_dir={run}", "format=numpy", f"out={a_file}/p.npz"]) == 2
    _one_line_error(capsys, "which is a file")
    assert train_main([*SMOKE, f"hydra.run.dir={a_file}"]) == 2
    _one_line_error(capsys, "hydra.run.dir", "is a file, not a folder")
    assert a_file.read_text() == "x"


def test_an_os_error_while_writing_is_one_line(run, tmp_path, monkeypatch, capsys) -> None:
    """A disk that fills or a folder made read-only after the check: the error names the path, exit 2."""
    from phev_marl.train import export

    def full_disk(path, data, **kw):  # noqa: ANN001, ANN003
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(export, "atomic_write_bytes", full_disk)
    assert cli_main(["export", f"run_dir={run}", "format=numpy", f"out={tmp_path / 'p.npz'}"]) == 2
    _one_line_error(capsys, "No space left on device", "p.npz")


# -- 2. a good run is never damaged --------------------------------------------------------------------


@pytest.mark.parametrize("argv", [
    ["evaluate", "cycle=udds", "out={run}/config.yaml"],
    ["evaluate", "cycle=udds", "out={run}/metrics.json"],
    ["export", "format=torchscript", "out={run}/checkpoints/last.pt"],
    ["export", "format=numpy", "out={run}/.hydra/p.npz"],
])
def test_no_command_but_train_writes_a_runs_own_files(run, argv, monkeypatch, capsys) -> None:
    monkeypatch.setattr(policy, "evaluate_run", _must_not_run)
    before = _digest(run)
    args = [a.format(run=run) for a in argv]
    assert cli_main([args[0], f"run_dir={run}", *args[1:]]) == 2
    _one_line_error(capsys, "would write over")
    assert _digest(run) == before


def test_export_into_the_runs_export_folder_is_allowed(run) -> None:
    before = _digest(run)
    assert cli_main(["export", f"run_dir={run}", "format=numpy"]) == 0
    after = _digest(run)
    assert after.pop("export/policy_best.npz") and after == before


class _Evil:
    def __reduce__(self):
        return (os.system, ("true",))


def _resume(run: Path) -> Trainer:
    return Trainer(micro_cfg(**{"trainer.episodes": 4, "trainer.resume": True}), run)


@pytest.mark.parametrize("damage", ["garbage", "crafted pickle", "another save", "no loss entry"])
def test_a_failed_resume_leaves_the_run_byte_for_byte(run, damage) -> None:
    replay = run / "checkpoints" / "replay.pt"
    if damage == "garbage":
        replay.write_bytes(b"garbage" * 100)
    elif damage == "crafted pickle":
        replay.write_bytes(pickle.dumps({"x": _Evil()}))
    elif damage == "another save":  # a readable buffer, but not the one the checkpoint was saved with
        torch.save(torch.load(replay, weights_only=True), replay, _use_new_zipfile_serialization=False)
    else:
        ckpt = checkpoint_path(run)
        state = read_checkpoint(ckpt)
        del state["learner"]["loss"]
        torch.save(with_integrity(state), ckpt)
    before = _digest(run)
    with pytest.raises(TrainerError, match=r"cannot resume: .*(replay.pt|last.pt)"):
        _resume(run)
    assert _digest(run) == before


def test_an_undamaged_copy_resumes(run) -> None:
    """The control of the test above: the same resume of the untouched run goes through."""
    assert _resume(run).train().history


# -- 3. damaged run files: one named error, one line, exit 2 ------------------------------------------


_DAMAGE = {
    "metrics.json holds a list": ("metrics.json", "[]", "metrics.json is damaged"),
    "metrics.json holds null": ("metrics.json", "null", "metrics.json is damaged"),
    "config.yaml malformed": ("config.yaml", "a: [1, 2\n b: }", "config.yaml' is not a readable YAML file"),
    "config.yaml holds a list": ("config.yaml", "- 1\n- 2\n", "not a run's config"),
    "config.yaml with a python tag": ("config.yaml", "seed: !!python/object/apply:os.system ['true']\n",
                                      "ConstructorError"),
}


@pytest.mark.parametrize("damage", sorted(_DAMAGE))
@pytest.mark.parametrize("command", ["evaluate", "compare", "export"])
def test_damaged_run_files_are_one_line_errors(run, tmp_path, damage, command, capsys) -> None:
    name, text, match = _DAMAGE[damage]
    (run / name).write_text(text)
    argv = {"evaluate": ["evaluate", f"run_dir={run}", "cycle=udds"],
            "compare": ["compare", "methods=multi", "cycles=udds", "initial_socs=0.28", f"runs.multi_agent={run}",
                        f"out={tmp_path / 'c'}"],
            "export": ["export", f"run_dir={run}", "format=numpy", f"out={tmp_path / 'p.npz'}"]}[command]
    assert cli_main(argv) == 2
    _one_line_error(capsys, match)


def test_a_checkpoint_without_its_networks_is_a_checkpoint_error(run, tmp_path, capsys) -> None:
    ckpt = checkpoint_path(run)
    state = read_checkpoint(ckpt)
    del state["learner"]["loss"]
    torch.save(with_integrity(state), ckpt)
    with pytest.raises(CheckpointError, match=r"last.pt.* lacks the networks"):
        read_checkpoint(ckpt)
    assert issubclass(CheckpointError, RunFileError) and issubclass(ExportFileError, RunFileError)
    for argv in (["evaluate", f"run_dir={run}", "cycle=udds"],
                 ["export", f"run_dir={run}", "format=numpy", f"out={tmp_path / 'p.npz'}"]):
        assert cli_main(argv) == 2
        _one_line_error(capsys, "lacks the networks")


@pytest.fixture(scope="module")
def exports(finished_run, tmp_path_factory) -> dict[str, Path]:
    """The finished run exported in each format."""
    d = tmp_path_factory.mktemp("exports")
    out = {}
    for fmt, suffix in (("numpy", ".npz"), ("torchscript", ".pt"), ("onnx", ".onnx")):
        if fmt == "onnx" and importlib.util.find_spec("onnxruntime") is None:
            continue
        out[fmt] = d / f"policy{suffix}"
        assert cli_main(["export", f"run_dir={finished_run}", f"format={fmt}", f"out={out[fmt]}"]) == 0
    return out


@pytest.mark.parametrize("suffix", [".npz", ".pt", ".onnx"])
def test_a_garbage_or_truncated_export_is_an_export_file_error(exports, tmp_path, suffix) -> None:
    if suffix == ".onnx":
        pytest.importorskip("onnxruntime")
    garbage = tmp_path / f"garbage{suffix}"
    garbage.write_bytes(b"garbage" * 50)
    with pytest.raises(ExportFileError, match=r"garbage.* is unreadable or damaged"):
        ExportedPolicy.load(garbage)
    good = next(p for p in exports.values() if p.suffix == suffix).read_bytes()
    truncated = tmp_path / f"truncated{suffix}"
    truncated.write_bytes(good[: len(good) // 2])
    with pytest.raises(ExportFileError, match=r"truncated"):
        ExportedPolicy.load(truncated)


def _npz_arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())
    return path


def test_bad_metadata_json_is_an_export_file_error(exports, tmp_path) -> None:
    arrays = _npz_arrays(exports["numpy"])
    arrays["phev_marl"] = np.array("{not json")
    arrays[SHA_KEY] = np.array(arrays_sha256(arrays))  # consistent, so the JSON itself is what is checked
    with pytest.raises(ExportFileError, match=r"bad_meta.npz: the 'phev_marl' metadata is not valid JSON"):
        ExportedPolicy.load(_write_npz(tmp_path / "bad_meta.npz", arrays))


# -- 4. damage that passed silently ---------------------------------------------------------------------


def _flip_in(data: bytes, needle: bytes, at: int = 5) -> bytes:
    """Flip one bit in every copy of ``needle``: a checkpoint may hold equal copies of a tensor (the kept
    policy and the current one, for example), and the copy read back must be a damaged one."""
    i = data.find(needle)
    assert i >= 0, "the tensor's bytes are not in the file"
    out = bytearray(data)
    while i >= 0:
        out[i + at] ^= 0x01
        i = data.find(needle, i + 1)
    return bytes(out)


def test_a_flipped_bit_in_last_pt_is_refused_naming_the_file(run, capsys) -> None:
    ckpt = checkpoint_path(run)
    state = read_checkpoint(ckpt)
    assert set(state[INTEGRITY_KEY]) == {"sha256", "package_version"}
    weights = state["best"]["actor"]["weight_0"].numpy().tobytes()
    ckpt.write_bytes(_flip_in(ckpt.read_bytes(), weights[:64]))
    assert torch.load(ckpt, weights_only=True)["best"]["actor"]["weight_0"].numpy().tobytes() != weights
    with pytest.raises(CheckpointError, match=r"last.pt.* fails its content check"):
        read_checkpoint(ckpt)
    assert cli_main(["evaluate", f"run_dir={run}", "cycle=udds"]) == 2
    _one_line_error(capsys, "last.pt", "fails its content check")
    before = _digest(run)
    assert train_main([*SMOKE, "trainer.episodes=4", "trainer.resume=true",
                       f"hydra.run.dir={run}"]) == 2
    _one_line_error(capsys, "cannot resume", "fails its content check")
    assert _digest(run) == before


def test_the_hash_covers_every_entry_whatever_it_holds(run) -> None:
    ckpt = checkpoint_path(run)
    state = read_checkpoint(ckpt)
    state["a_new_entry"] = {"kept": torch.ones(3)}
    torch.save(with_integrity(state), ckpt)
    assert torch.equal(read_checkpoint(ckpt)["a_new_entry"]["kept"], torch.ones(3))
    loaded = torch.load(ckpt, weights_only=True)
    loaded["a_new_entry"]["kept"][1] = 2.0
    torch.save(loaded, ckpt)
    with pytest.raises(CheckpointError, match="fails its content check"):
        read_checkpoint(ckpt)


def test_a_checkpoint_without_a_hash_loads_with_a_warning(run) -> None:
    ckpt = checkpoint_path(run)
    state = read_checkpoint(ckpt)
    del state[INTEGRITY_KEY]
    torch.save(state, ckpt)
    with pytest.warns(UserWarning, match=r"carries no content hash"):
        assert read_checkpoint(ckpt)["episode"] == state["episode"]


def test_non_finite_weights_are_refused_at_load_and_export(run, tmp_path, capsys) -> None:
    ckpt = checkpoint_path(run)
    state = read_checkpoint(ckpt)
    for weights in (state["learner"]["loss"], state["best"]["actor"]):
        for k, v in weights.items():
            if "weight" in k:
                v.fill_(float("nan"))
    torch.save(with_integrity(state), ckpt)  # a consistent file: only the values are wrong
    with pytest.raises(CheckpointError, match=r"last.pt.* non-finite"):
        read_checkpoint(ckpt)
    assert cli_main(["export", f"run_dir={run}", "format=numpy", f"out={tmp_path / 'nan.npz'}"]) == 2
    _one_line_error(capsys, "non-finite")
    assert not (tmp_path / "nan.npz").exists()


def test_a_flipped_byte_in_an_export_is_refused_naming_the_file(exports, tmp_path) -> None:
    arrays = _npz_arrays(exports["numpy"])
    arrays["net0_w0"] = arrays["net0_w0"].copy()
    arrays["net0_w0"].reshape(-1).view(np.uint8)[5] ^= 0x01  # a valid archive, a changed weight
    with pytest.raises(ExportFileError, match=r"flipped.npz.* fails its content check"):
        ExportedPolicy.load(_write_npz(tmp_path / "flipped.npz", arrays))
    arrays = _npz_arrays(exports["numpy"])
    arrays["net0_w0"] = np.full_like(arrays["net0_w0"], np.nan)
    arrays[SHA_KEY] = np.array(arrays_sha256(arrays))
    with pytest.raises(ExportFileError, match=r"nan.npz.* non-finite"):
        ExportedPolicy.load(_write_npz(tmp_path / "nan.npz", arrays))
    for fmt in ("torchscript", "onnx"):
        if fmt not in exports:
            continue
        data = exports[fmt].read_bytes()
        w0 = _npz_arrays(exports["numpy"])["net0_w0"]  # the first layer's weights, (in, out)
        needle = np.ascontiguousarray(w0.T).tobytes()[:32]
        if data.find(needle) < 0:
            needle = w0.tobytes()[:32]
        flipped = tmp_path / f"flipped{exports[fmt].suffix}"
        flipped.write_bytes(_flip_in(data, needle))
        with pytest.raises(ExportFileError, match=rf"flipped{exports[fmt].suffix}"):
            ExportedPolicy.load(flipped)
    for path in exports.values():  # the untouched files load, without a warning
        ExportedPolicy.load(path)


# -- 5. values: checked before the run dir is written ---------------------------------------------------


@pytest.mark.parametrize("override,match", [
    ("trainer.progress=2", r"trainer.progress must be true or false, got '2'"),
    ("trainer.save_replay_buffer=0.5", r"trainer.save_replay_buffer must be true or false"),
    ("trainer.eval_cycles=[]", r"trainer.eval_cycles must be a non-empty list"),
    ("seed=4294967296", r"seed must be an integer in \[0, 4294967295\]"),
    ("agent.noise.eps_end=2.0", r"agent.noise.eps_end \(2.0\) must be <= agent.noise.eps_init"),
    ("agent.actor_cells=2000000", r"needs at least .* GiB of memory \(agent.actor_cells"),
    ("agent.buffer_size=100000000000", r"needs at least .* GiB of memory \(agent.buffer_size"),
    ("agent.buffer_size=1e11", r"agent.buffer_size must be an integer, got 1e11; write 100000000000"),
    ("env.num_envs=2e7", r"env.num_envs must be an integer, got 2e7"),
    ("trainer.num_threads=10000", r"trainer.num_threads must be an integer in \[1, "),
    ("+env.foo=1", r"env.foo is not a config key"),
])
def test_values_are_rejected_before_the_run_dir_is_written(tmp_path, override, match, capsys) -> None:
    run = tmp_path / "run"
    assert train_main([*SMOKE, override, f"hydra.run.dir={run}"]) == 2
    err = _one_line_error(capsys)
    assert __import__("re").search(match, err), err
    assert not run.exists()


def test_the_memory_estimate_passes_the_default_config() -> None:
    validate(default_config())
    cfg = default_config()
    OmegaConf.update(cfg, "env.num_envs", 20_000_000, merge=False)
    OmegaConf.update(cfg, "trainer.frames_per_batch", 20_000_000, merge=False)
    with pytest.raises(ConfigError, match=r"GiB of memory .*env.num_envs"):
        validate(cfg)


def test_a_cycle_longer_than_the_bound_names_the_file_and_row(tmp_path) -> None:
    path = tmp_path / "long.csv"
    path.write_text("time_s,speed_kmh\n0,0\n1,10\n2000000,0\n")
    with pytest.raises(ValueError, match=r"long.csv, line 4: time_s = 2e\+06 .* beyond the longest cycle"):
        cycles.load(path)


def test_the_torchrl_env_names_a_missing_action() -> None:
    from phev_marl.envs import make_torchrl_env

    env = make_torchrl_env(cycle="udds", num_envs=1)
    td = env.reset()
    with pytest.raises(ValueError, match=r"step\(\) needs the action at key \('agents', 'action'\)"):
        env.step(td)


def test_exports_without_a_hash_load_with_a_warning(exports, tmp_path) -> None:
    """Files exported before the content hash: loaded unchecked, and the warning says so."""
    from phev_marl.control.exported import _onnx_split

    arrays = _npz_arrays(exports["numpy"])
    del arrays[SHA_KEY]
    old = {"numpy": _write_npz(tmp_path / "old.npz", arrays)}
    extra = {"phev_marl.json": ""}
    module = torch.jit.load(str(exports["torchscript"]), _extra_files=extra)
    old["torchscript"] = tmp_path / "old.pt"
    torch.jit.save(module, str(old["torchscript"]), _extra_files={"phev_marl.json": extra["phev_marl.json"]})
    if "onnx" in exports:
        old["onnx"] = tmp_path / "old.onnx"
        stripped, sha = _onnx_split(exports["onnx"].read_bytes())
        assert sha is not None
        old["onnx"].write_bytes(stripped)
    x = np.zeros((2, ExportedPolicy.load(exports["numpy"]).n_features), np.float32)
    for fmt, path in old.items():
        with pytest.warns(UserWarning, match=r"carries no content hash"):
            policy_ = ExportedPolicy.load(path)
        assert np.allclose(policy_.act(x), ExportedPolicy.load(exports[fmt]).act(x), atol=1e-6), fmt


def test_train_main_leaves_the_root_logger_as_it_found_it(tmp_path) -> None:
    """Hydra's job logging (a file handler in the run dir, a console handler on the stderr of the moment)
    goes when train_main returns: a rejected run's dir is removed, and a later log record must not try to
    open a file in it (a FileNotFoundError in whatever logs next in this process)."""
    import logging

    root = logging.getLogger()
    before = root.handlers[:]
    assert train_main([*SMOKE, "env.initial_soc=0.9", f"hydra.run.dir={tmp_path / 'run'}"]) == 2
    assert not (tmp_path / "run").exists()
    assert root.handlers == before
    logging.getLogger("phev_marl.test").warning("a record after the rejected run")


def test_keep_finished_keeps_this_configs_finished_run_and_no_other(tmp_path, capsys) -> None:
    """``trainer.keep_finished=true`` (what ``phev-marl studies`` passes its jobs): a run dir holding
    the same config's finished run is kept untouched; a finished run of another config is not kept
    (naming the keys that differ) and the job is refused as any new run into a used run dir."""
    run = tmp_path / "run"
    assert train_main([*SMOKE, "trainer.episodes=1", f"hydra.run.dir={run}"]) == 0
    files = [run / "metrics.json", run / "config.yaml", run / "checkpoints" / "last.pt"]
    before = [p.stat().st_mtime_ns for p in files]
    capsys.readouterr()
    assert train_main([*SMOKE, "trainer.episodes=1", "trainer.keep_finished=true", "trainer.progress=false",
                       f"hydra.run.dir={run}"]) == 0
    assert "holds this config's finished run; kept, not trained again" in capsys.readouterr().out
    assert [p.stat().st_mtime_ns for p in files] == before
    assert train_main([*SMOKE, "trainer.episodes=1", "seed=1", "trainer.keep_finished=true",
                       f"hydra.run.dir={run}"]) == 2
    err = capsys.readouterr().err
    assert "holds a finished run of another config (it differs in seed); not kept" in err
    assert "already holds a run" in err and [p.stat().st_mtime_ns for p in files] == before

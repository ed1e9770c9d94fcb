"""The `wbm` command as a user meets it: a bad input path is one line on stderr, exit status 2,
no traceback, nothing written; `--debug` shows the traceback; a bug keeps its traceback."""

import pytest

from wbm import cli

MISSING = "/nonexistent/wbm-test-input"


def _leaves(tree, prefix=()):
    for name, entry in tree.items():
        if isinstance(entry, tuple):
            yield from _leaves(entry[1], prefix + (name,))
        else:
            yield prefix + (name,)


# Every subcommand with an input path: its words and the arguments naming a missing input
# and an output under the test's folder ({out}).
BAD_INPUT = {
    ("plan",): [f"{MISSING}.npz", "--out", "{out}/p.plan.npz"],
    ("view",): [f"{MISSING}.npz", "--screenshot", "{out}/v.png"],
    ("data", "stats"): [f"{MISSING}.npz", "--png", "{out}/s.png"],
    ("data", "retarget"): [f"{MISSING}.npz"],
    ("data", "import-arctic"): [MISSING, "--out", "{out}/a.npz"],
    ("data", "import-oakink2"): [MISSING, "scene_01__A001++seq__x", "--out", "{out}/o.npz"],
    ("data", "import-motion"): [f"{MISSING}.csv", "--out", "{out}/motions"],
    ("train", "inpaint"): ["--motions", MISSING, "--out", "{out}/run"],
    ("train", "tracker"): ["--motions", MISSING, "--out", "{out}/run"],
    ("train", "residual"): ["--demo", f"{MISSING}.npz", "--out", "{out}/run", "--iterations", "1"],
    ("eval", "plan"): ["--motions", MISSING, "--out", "{out}/eval/results.md"],
    ("eval", "tracker"): [MISSING, "--out", "{out}/eval"],
    ("eval", "residual"): [MISSING, "--out", "{out}/eval"],
    ("export", "onnx"): [MISSING, "--out", "{out}/p.onnx"],
}
NO_INPUT = {("robots",), ("data", "synth"), ("data", "motions")}  # they only write


def test_every_subcommand_is_covered():
    leaves = set(_leaves(cli.command_tree()))
    assert leaves == set(BAD_INPUT) | NO_INPUT, leaves ^ (set(BAD_INPUT) | NO_INPUT)


@pytest.mark.parametrize("words", sorted(BAD_INPUT), ids=" ".join)
def test_a_missing_input_is_one_line_exit_2_nothing_written(words, tmp_path, capsys):
    args = list(words) + [a.format(out=tmp_path) for a in BAD_INPUT[words]]
    with pytest.raises(SystemExit) as e:
        cli.main(args)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"wbm {' '.join(words)}: ") and MISSING in lines[0], err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_debug_shows_the_traceback(tmp_path, monkeypatch):
    from wbm.demo.format import DemoFormatError

    with pytest.raises(DemoFormatError, match="no such file"):
        cli.main(["data", "stats", f"{MISSING}.npz", "--debug"])
    monkeypatch.setenv("WBM_DEBUG", "1")
    with pytest.raises(DemoFormatError, match="no such file"):
        cli.main(["data", "stats", f"{MISSING}.npz"])


def test_an_existing_folder_as_output_is_a_clean_error(tmp_path, capsys):
    """`--out` naming a folder where a file goes: the OSError names the path (was an IsADirectoryError traceback)."""
    import shutil

    demo = tmp_path / "box_lift.npz"
    shutil.copy(cli.__file__.replace("wbm/cli.py", "data/demos/box_lift.npz"), demo)
    (tmp_path / "taken").mkdir()
    with pytest.raises(SystemExit) as e:
        cli.main(["data", "stats", str(demo), "--png", str(tmp_path / "taken")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err == f"wbm data stats: {tmp_path / 'taken'}: is a folder; give the path of a file to write\n", err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box_lift.npz", "taken"] and not any((tmp_path / "taken").iterdir())


def test_a_checkpoint_of_another_kind_is_named(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["export", "onnx", cli.__file__.replace("wbm/cli.py", "data/checkpoints/inpaint")])
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert "config.json: this is an inpainting-planner checkpoint (format wbm.inpaint), not a policy checkpoint" in err, err


def test_a_bug_keeps_its_traceback(monkeypatch):
    from wbm.demo import commands

    def broken(self):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(commands.Stats, "run", broken)
    with pytest.raises(ZeroDivisionError):
        cli.main(["data", "stats", "x.npz"])


def test_ctrl_c_is_one_line(monkeypatch, capsys):
    from wbm.demo import commands

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(commands.Stats, "run", interrupted)
    with pytest.raises(SystemExit) as e:
        cli.main(["data", "stats", "x.npz"])
    assert e.value.code == 130 and capsys.readouterr().err == "wbm data stats: interrupted\n"


def test_every_project_error_type_is_a_wbm_error():
    """The handler knows a user error by `WbmError`: every error class of the rooms derives from it."""
    import importlib
    import inspect
    import pathlib

    from wbm.errors import WbmError

    root = pathlib.Path(cli.__file__).parent
    skip = {"wbm.rl.env"}  # EnvInterfaceError: an env written against the wrong interface is a bug
    found = []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        if "Error(" not in text or "class " not in text:
            continue
        name = ".".join(path.relative_to(root.parent).with_suffix("").parts)
        if name in skip or name.endswith("commands") or "torch" in text and "inpaint" not in name:
            continue
        module = importlib.import_module(name)
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == name and issubclass(cls, Exception):
                found.append(cls)
                assert issubclass(cls, WbmError), f"{name}.{cls_name}"
    assert len(found) >= 15


def test_the_tracker_has_one_iteration_setting(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "tracker", "--ppo.num-iterations", "10", "--train.iterations", "20", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "a tracker run's length is --train.iterations (20)" in err, err
    assert not (tmp_path / "run").exists()


def test_residual_training_has_a_jax_cache_and_names_the_device_minutes():
    import tyro

    from wbm.residual.train import device_minutes

    cmd = tyro.cli(cli._as_union(cli.command_tree()), args=["train", "residual", "--demo", "d.npz"], config=(tyro.conf.OmitSubcommandPrefixes,))
    assert str(cmd.jax_cache) == ".cache/jax"
    cmd = tyro.cli(cli._as_union(cli.command_tree()), args=["train", "residual", "--jax-cache", "None"], config=(tyro.conf.OmitSubcommandPrefixes,))
    assert cmd.jax_cache is None
    assert device_minutes("cpu") == "CPU-minutes" and device_minutes("NVIDIA H100 80GB HBM3") == "GPU-minutes"


def test_no_help_text_speaks_of_a_gpu_machines_out(capsys):
    for words in (["train", "residual"], ["train", "tracker"], ["eval", "tracker"]):
        with pytest.raises(SystemExit):
            cli.main([*words, "--help"])
        assert "$OUT" not in capsys.readouterr().out


def test_train_residual_with_a_demo_lacking_its_reference_leaves_nothing(tmp_path, capsys):
    import shutil

    demo = tmp_path / "in" / "box_lift.npz"
    demo.parent.mkdir()
    shutil.copy(cli.__file__.replace("wbm/cli.py", "data/demos/box_lift.npz"), demo)  # no box_lift.sharpa_ref.npz beside it
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "residual", "--demo", str(demo), "--out", str(tmp_path / "run"), "--iterations", "1", "--jax-cache", "None"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("wbm train residual: ") and "no Sharpa hand reference" in err, err
    assert not (tmp_path / "run").exists()

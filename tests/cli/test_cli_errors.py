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
    ("export", "policy"): [MISSING, "--out", "{out}/copy"],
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


def test_debug_shows_the_traceback_and_keeps_the_exit_status(monkeypatch, capsys):
    """`--debug` (or WBM_DEBUG=1) prints the traceback of a user error, then its one line; the status stays 2."""
    for args in (["data", "stats", f"{MISSING}.npz", "--debug"], ["--debug", "data", "stats", f"{MISSING}.npz"]):
        with pytest.raises(SystemExit) as e:
            cli.main(args)
        err = capsys.readouterr().err
        assert e.value.code == 2, err
        assert "Traceback" in err and "DemoFormatError" in err and err.endswith(f"wbm data stats: {MISSING}.npz: no such file\n"), err
    monkeypatch.setenv("WBM_DEBUG", "1")
    with pytest.raises(SystemExit) as e:
        cli.main(["data", "stats", f"{MISSING}.npz"])
    assert e.value.code == 2 and "Traceback" in capsys.readouterr().err


@pytest.mark.parametrize("words", [("plan",), ("data", "stats"), ("train", "residual"), ("robots",)], ids=" ".join)
def test_every_command_lists_debug_in_its_help(words, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([*words, "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and "--debug" in out and "traceback" in out, out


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
    from wbm.commands import data as commands

    def broken(self):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(commands.Stats, "run", broken)
    with pytest.raises(ZeroDivisionError):
        cli.main(["data", "stats", "x.npz"])


def test_ctrl_c_is_one_line(monkeypatch, capsys):
    from wbm.commands import data as commands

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
        if name in skip or name.startswith("wbm.commands") or "torch" in text and "inpaint" not in name:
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


# Commands that write, an output in an unwritable folder ({ro}) and the library call that does the work:
# the output is refused, naming the user's path, before that call (it is replaced by one that fails the test).
WORK_AFTER_OUTPUT_CHECK = {
    ("plan",): (["{demo}", "--out", "{ro}/p.plan.npz"], "wbm.motion.hand_traj", "plan_input_kind"),
    ("view",): (["{demo}", "--screenshot", "{ro}/v.png"], "wbm.viewer.scene_graph", "build_scene_graph"),
    ("data", "stats"): (["{demo}", "--png", "{ro}/s.png"], "wbm.demo.format", "load_demo"),
    ("eval", "tracker"): (["{repo}/data/checkpoints/tracker", "--out", "{ro}/eval"], "wbm.tracker.evaluate", "evaluate_tracker"),
    ("eval", "plan"): (["--out", "{ro}/results.md"], "wbm.inpaint.evaluate", "evaluate_planners"),
    ("export", "onnx"): (["{repo}/data/checkpoints/tracker", "--out", "{ro}/t.onnx"], "wbm.export.onnx", "export_onnx"),
    ("export", "policy"): (["{repo}/data/checkpoints/tracker", "--out", "{ro}/copy"], "wbm.rl.checkpoint", "write_policy_copy"),
    ("data", "synth"): (["--out", "{ro}/demos"], "wbm.demo.synth", "synth_demo"),
}


@pytest.mark.parametrize("words", sorted(WORK_AFTER_OUTPUT_CHECK), ids=" ".join)
def test_an_unwritable_output_is_refused_before_the_work(words, tmp_path, monkeypatch, capsys):
    import importlib
    import os
    import pathlib

    repo = pathlib.Path(cli.__file__).parents[1]
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if pathlib.Path(p) == ro else real_access(p, mode, **kw))
    args, module, work = WORK_AFTER_OUTPUT_CHECK[words]

    def started(*_, **__):
        raise AssertionError(f"{module}.{work} ran before the output was checked")

    monkeypatch.setattr(importlib.import_module(module), work, started)
    fill = {"demo": repo / "data" / "demos" / "box_lift.npz", "ro": ro, "repo": repo}
    with pytest.raises(SystemExit) as e:
        cli.main([*words, *[a.format(**fill) for a in args]])
    err = capsys.readouterr().err
    named = pathlib.Path(args[-1].format(**fill))
    assert e.value.code == 2 and err == f"wbm {' '.join(words)}: {named}: cannot write here ({ro}: Permission denied)\n", err
    assert list(ro.iterdir()) == []


@pytest.mark.parametrize(
    "words, args",
    [
        (("plan",), ["{demo}", "--out", "{tmp}/x.txt"]),
        (("view",), ["{demo}", "--screenshot", "{tmp}/v.jpg"]),
        (("view",), ["{demo}", "--record", "{tmp}/v.webm"]),
        (("data", "stats"), ["{demo}", "--png", "{tmp}/s.svg"]),
    ],
    ids=["plan txt", "view jpg", "view webm", "data stats svg"],
)
def test_an_output_of_the_wrong_kind_is_refused_before_the_work(words, args, tmp_path, monkeypatch, capsys):
    """`plan --out x.txt` wrote an npz into x.txt; `--screenshot v.jpg` failed only after loading the files."""
    import pathlib

    import wbm.viewer.scene_graph as scene_graph

    monkeypatch.setattr(scene_graph, "build_scene_graph", lambda *a, **k: pytest.fail("loaded before the check"))
    fill = {"demo": pathlib.Path(cli.__file__).parents[1] / "data" / "demos" / "box_lift.npz", "tmp": tmp_path}
    with pytest.raises(SystemExit) as e:
        cli.main([*words, *[a.format(**fill) for a in args]])
    err = capsys.readouterr().err
    bad = args[-1].format(**fill)
    assert e.value.code == 2 and f"{args[-2]} {bad}: the file is written as ." in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_default_outputs_go_under_runs_not_the_shipped_data(tmp_path, monkeypatch, capsys):
    """No command writes into data/ unless told to (`wbm plan` wrote data/demos/<demo>.plan.npz, `wbm data
    stats` a PNG beside the demo, `wbm export onnx` into data/checkpoints/tracker)."""
    import dataclasses
    import pathlib

    from wbm.commands.export import default_onnx_path
    from wbm.commands.plan import Plan

    for words in _leaves(cli.command_tree()):
        command = cli.command_tree()
        for w in words:
            command = command[w][1] if isinstance(command[w], tuple) else command[w]
        for f in dataclasses.fields(command):
            if f.name in ("out", "png") and f.default is not dataclasses.MISSING and f.default is not None:
                assert pathlib.Path(f.default).parts[0] == "runs", (words, f.name, f.default)
    demo = pathlib.Path(cli.__file__).parents[1] / "data" / "demos" / "box_lift.npz"
    assert Plan(demo=demo).out_path() == pathlib.Path("runs/plans/box_lift.plan.npz")
    assert default_onnx_path(pathlib.Path("data/checkpoints/tracker")) == pathlib.Path("runs/export/tracker.onnx")
    assert default_onnx_path(pathlib.Path("runs/t/checkpoints/iter_00000100")) == pathlib.Path("runs/export/t_iter_00000100.onnx")
    monkeypatch.chdir(tmp_path)
    cli.main(["data", "stats", str(demo)])
    assert (tmp_path / "runs" / "stats" / "box_lift.stats.png").is_file()
    assert f"wrote {pathlib.Path('runs/stats/box_lift.stats.png')}" in capsys.readouterr().out


@pytest.mark.parametrize(
    "flags, named",
    [
        (["--robot", "g1_dex3", "--sharpa.playback-speed", "1.0"], "--sharpa.playback-speed"),
        (["--robot", "g1_dex3", "--sharpa.no-hand-self-collision"], "--sharpa.hand-self-collision"),
        (["--robot", "g1_dex3", "--sharpa.table-collision", "box"], "--sharpa.table-collision"),
        (["--g1.weights.object-rot", "5"], "--g1.weights.object-rot"),
        (["--g1.max-object-rot-err", "0.7", "--g1.iterations", "4"], "--g1.max-object-rot-err, --g1.iterations"),
        (["--ppo.num-envs", "4"], "--ppo.num-envs"),
        (["--algo", "ppo", "--flashsac.n-step", "5"], "--flashsac.n-step"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else None,
)
def test_an_option_of_a_group_the_run_does_not_use_is_an_error_naming_it(flags, named, tmp_path, capsys):
    """`--env.playback-speed` and `--env.hand-self-collision` were silently ignored with `--robot g1_dex3`; the
    other robot's task and the learner `--algo` does not pick are refused the same way, naming the options."""
    import pathlib

    demo = pathlib.Path(cli.__file__).parents[1] / "data" / "demos" / "box_lift.npz"
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "residual", "--demo", str(demo), *flags, "--iterations", "1", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"{named}: not used with" in err, err
    assert not (tmp_path / "run").exists()


def test_contact_weights_and_the_learners_iterations_are_the_commands(tmp_path, capsys):
    """The contact terms' weights are the variant's (`--contact-reward`, `--variants`) and a run's length is
    `--iterations`/`--max-minutes`: given in the groups, they would be overwritten, so they are refused."""
    import pathlib

    demo = pathlib.Path(cli.__file__).parents[1] / "data" / "demos" / "box_lift.npz"
    for flags, named in ((["--sharpa.weights.cws", "3"], "--sharpa.weights.cws"),
                         (["--flashsac.num-iterations", "7"], "--flashsac.num-iterations 7")):
        with pytest.raises(SystemExit) as e:
            cli.main(["train", "residual", "--demo", str(demo), *flags, "--iterations", "1", "--out", str(tmp_path / "run")])
        err = capsys.readouterr().err
        assert e.value.code == 2 and named in err and "leave" in err, err
    assert not (tmp_path / "run").exists()


def test_a_misspelt_option_is_matched_against_its_own_commands_options_only(capsys):
    """`wbm eval tracker CKPT --episodes 3` suggested `--episodes` of `wbm eval residual` and `--eval-episodes` of
    `wbm train residual`, options the command does not have."""
    with pytest.raises(SystemExit) as e:
        cli.main(["eval", "tracker", "x", "--episodes", "3"])
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert e.value.code == 2 and "--episodes" in text, text
    assert "eval residual" not in text and "train residual" not in text, text
    with pytest.raises(SystemExit):
        cli.main(["plan", "x.npz", "--standof", "0.3"])
    captured = capsys.readouterr()
    assert "--standoff" in captured.out + captured.err  # its own option is still suggested

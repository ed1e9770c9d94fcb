"""The `wbm` command: tyro subcommands built from frozen dataclasses.

Each command is a dataclass whose fields are its options (field docstrings are
the help text) and whose `run()` calls down into the libraries. Commands live in
`wbm/commands/`, one module per command group, above every library room; this
file only arranges them into the command tree and decides how errors and
library noise reach the user.
Register only commands that work.

Errors: a `WbmError` (every room's error type derives from it) or an OSError
naming a file prints as one line, `wbm <command>: <message>`, on stderr with
exit status 2, and so does a command's `SystemExit("message")`; Ctrl-C prints
`wbm <command>: interrupted` (status 130). Anything else is a bug and keeps its
traceback. `--debug` (anywhere on the line, listed in every command's help) or
`WBM_DEBUG=1` shows every traceback and every library message; a user error
still exits with status 2 then.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.abc
import importlib.machinery
import io
import os
import sys
import traceback
import warnings
from typing import Annotated, Any, Union

import tyro

from wbm.errors import WbmError

USER_ERROR_STATUS = 2  # as argparse/tyro use for a bad command line
INTERRUPTED_STATUS = 130  # 128 + SIGINT, what a shell reports for Ctrl-C
BROKEN_PIPE_STATUS = 141  # 128 + SIGPIPE
DEBUG_FLAG = "--debug"
DEBUG_HELP = "Show the traceback of an error and every library message (also: WBM_DEBUG=1); a user error still exits 2."
# Lines that `mujoco.mjx.warp` prints to stdout on import when the optional warp backend is
# not installed; wbm never uses that backend unless asked (and MJX raises then).
WARP_IMPORT_NOISE = ("Failed to import warp", "Failed to import mujoco_warp")


def command_tree() -> dict[str, Any]:
    """The command tree: a name maps to a command dataclass or to a group.

    A group is a `(description, {name: command-or-group})` pair. The command
    modules import inside: at the top they would double `import wbm.cli`
    (0.26 -> 0.49 s, best of 5 on the 2-core CPU at load 5, 2026-12-24).
    """
    from wbm.commands.data import data_group
    from wbm.commands.export import ExportOnnx, ExportPolicy
    from wbm.commands.inpaint import EvalPlan, TrainInpaint
    from wbm.commands.plan import Plan
    from wbm.commands.residual import EvalResidual, TrainResidual
    from wbm.commands.robots import Robots
    from wbm.commands.tracker import EvalTracker, TrainTracker
    from wbm.commands.view import View

    return {
        "robots": Robots,
        "data": data_group(),
        "plan": Plan,
        "view": View,
        "train": ("Train models", {"inpaint": TrainInpaint, "tracker": TrainTracker, "residual": TrainResidual}),
        "eval": ("Evaluate planners and policies", {"plan": EvalPlan, "tracker": EvalTracker, "residual": EvalResidual}),
        "export": ("Export policies", {"onnx": ExportOnnx, "policy": ExportPolicy}),
    }


def _with_debug_option(command: type) -> type:
    """`command` with a `--debug` option for its help page. `main` takes the flag off the line before
    parsing (it may stand anywhere) and sets the field afterwards, so that a command can let its libraries
    speak (`wbm view --debug` shows viser's banner)."""
    debug = Annotated[bool, tyro.conf.arg(help=DEBUG_HELP), tyro.conf.FlagCreatePairsOff]
    return dataclasses.make_dataclass(
        command.__name__, [("debug", debug, dataclasses.field(default=False))], bases=(command,), frozen=True,
        namespace={"__doc__": command.__doc__, "__module__": command.__module__},
    )


def _cli_default(command: type, with_debug: type, argv: list[str]) -> Any:
    """The defaults of `command` on the line `argv`: its `cli_default(argv)` where it has one (defaults that
    depend on an option: `wbm train residual --robot`'s recipe) as a `with_debug` instance, else None
    (the dataclass's own)."""
    make = getattr(command, "cli_default", None)
    if make is None:
        return None
    default = make(argv)
    return with_debug(**{f.name: getattr(default, f.name) for f in dataclasses.fields(default)})


def _as_union(tree: dict[str, Any]) -> Any:
    members = []
    for name, entry in tree.items():
        if isinstance(entry, tuple):
            description, subtree = entry
            members.append(Annotated[_as_union(subtree), tyro.conf.subcommand(name=name, description=description)])
        else:
            members.append(Annotated[_with_debug_option(entry), tyro.conf.subcommand(name=name)])
    if len(members) == 1:  # a Union of one member collapses (even Union[X, X]); a hidden None keeps the level
        return Union[members[0], Annotated[None, tyro.conf.Suppress]]
    return Union[tuple(members)]


def command_name(argv: list[str], tree: dict[str, Any] | None = None) -> str:
    """`wbm data stats` for `["data", "stats", "x.npz"]`: the subcommand words that lead argv."""
    tree = command_tree() if tree is None else tree
    words = ["wbm"]
    for arg in argv:
        entry = tree.get(arg)
        if entry is None:
            break
        words.append(arg)
        if not isinstance(entry, tuple):
            break
        tree = entry[1]
    return " ".join(words)


def _leaf(tree: dict[str, Any], words: list[str]) -> type | None:
    """The command that `words` (as `command_name` found them) name, or None when they stop at a group."""
    entry: Any = (None, tree)
    for word in words:
        entry = entry[1][word]
    return None if isinstance(entry, tuple) else entry


def is_user_error(err: BaseException) -> bool:
    """A project error (`WbmError`) or a file-system error naming its file; anything else is a bug."""
    return isinstance(err, WbmError) or (isinstance(err, OSError) and err.filename is not None)


def user_message(err: BaseException) -> str:
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        return f"{err.filename}: {err.strerror}"
    return str(err) or type(err).__name__


class _QuietImport(importlib.abc.MetaPathFinder):
    """Imports `module` with its stdout lines that start with one of `noise` dropped."""

    def __init__(self, module: str, noise: tuple[str, ...]) -> None:
        self.module, self.noise = module, noise

    def find_spec(self, fullname, path, target=None):
        if fullname != self.module:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module, noise = spec.loader.exec_module, self.noise

        def quiet_exec_module(module) -> None:
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    exec_module(module)
            finally:
                kept = [line for line in buf.getvalue().splitlines() if not line.startswith(noise)]
                if kept:
                    print("\n".join(kept))

        spec.loader.exec_module = quiet_exec_module
        return spec


def quiet_libraries() -> None:
    """Silence what libraries print that a wbm user cannot act on (the CLI's choice, not the library's):
    MJX's "Failed to import warp" lines, XLA's C++ log (its "Very slow compile?" banners are
    errors by XLA's levels; set TF_CPP_MIN_LOG_LEVEL yourself to keep them), and numpy's
    "smallest subnormal is zero" warning (a library built with flush-to-zero was loaded)."""
    if not any(isinstance(f, _QuietImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietImport("mujoco.mjx.warp", WARP_IMPORT_NOISE))
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    warnings.filterwarnings("ignore", message="The value of the smallest subnormal", category=UserWarning)


def _fail(name: str, message: str, status: int) -> None:
    sys.stdout.flush()
    print(message if message.startswith("wbm ") else f"{name}: {message}", file=sys.stderr, flush=True)
    raise SystemExit(status)


def main(argv: list[str] | None = None) -> None:
    """Run one `wbm` command line (default: `sys.argv[1:]`)."""
    try:
        _main(argv)
    except BrokenPipeError:  # `wbm ... | head` closed the pipe: stop quietly, as other commands do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush must not fail again
        raise SystemExit(BROKEN_PIPE_STATUS) from None


def parse(args: list[str]) -> tuple[str, Any]:
    """`(command name, command)` of a command line without `--debug` (tyro exits 2 on a bad one)."""
    tree = command_tree()
    name = command_name(args, tree)
    description = (
        "wbm: whole-body dexterous manipulation from human hand-object demonstrations. "
        f"Add {DEBUG_FLAG} (or set WBM_DEBUG=1) to any command to see the traceback of an error."
    )
    words = name.split()[1:]
    leaf = _leaf(tree, words)
    if leaf is not None:  # parse that command alone: a misspelt option is matched against its own options only
        command_args = args[len(words):]
        cls = _with_debug_option(leaf)
        command = tyro.cli(cls, prog=name, args=command_args, default=_cli_default(leaf, cls, command_args),
                           config=(tyro.conf.OmitSubcommandPrefixes,))
    else:
        command = tyro.cli(
            _as_union(tree), prog="wbm", args=args, description=description, config=(tyro.conf.OmitSubcommandPrefixes,)
        )
    return name, command


def _main(argv: list[str] | None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    debug = DEBUG_FLAG in args or os.environ.get("WBM_DEBUG", "") not in ("", "0")
    args = [a for a in args if a != DEBUG_FLAG]
    if not debug:
        quiet_libraries()
    name, command = parse(args)
    if debug and dataclasses.is_dataclass(command):
        command = dataclasses.replace(command, debug=True)
    try:
        command.run()
    except KeyboardInterrupt:
        if debug:
            raise
        _fail(name, "interrupted", INTERRUPTED_STATUS)
    except SystemExit as exit_:
        if isinstance(exit_.code, str):  # a command's own one-line message
            _fail(name, exit_.code, USER_ERROR_STATUS)
        raise
    except Exception as err:
        if isinstance(err, BrokenPipeError) or not is_user_error(err):
            raise
        if debug:  # the whole traceback, and still the status of a user error
            traceback.print_exc()
        _fail(name, user_message(err), USER_ERROR_STATUS)


if __name__ == "__main__":
    main()

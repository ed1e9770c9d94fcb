"""The `wbm` command's subcommands: the top floor of the project.

One module per command group (`data`, `plan`, `inpaint`, `tracker`, `residual`, `view`,
`export`, `robots`). A command is a frozen dataclass whose fields are its options and whose
`run()` parses, checks paths and calls down into the libraries; the work lives there. These
modules may import any room; no library module imports them (`tests/cli/test_structure.py`).
Heavy packages (jax, mujoco, torch) are imported inside `run` so that `wbm --help` stays fast.
"""

"""The G1 residual job of the tests (conftest.py's `g1_job`): one learner config and one command, so the G1 chain
and the G1 FlashSAC test compile the same programs (a uniquely named module: `conftest` names collide)."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
from unittest import mock

from residual_data import BOX_LIFT

G1_JOB_ITERATIONS = 2  # the first only collects (warm-up of 9 transitions, 8 per iteration), the second updates


def g1_tiny_flashsac():
    """The release's G1 FlashSAC recipe at test sizes: 2 envs x 4 steps, 16-wide networks, a 64-transition buffer."""
    from wbm.residual.learners import flashsac_recipe

    recipe = flashsac_recipe("g1_dex3", num_envs=2)
    return dataclasses.replace(
        recipe, num_steps=4, updates_per_collection=2, batch_size=8, buffer_capacity=2 * 32, learning_starts=9, n_step=3,
        precision="fp32", network=dataclasses.replace(recipe.network, actor_width=16, critic_width=16),
    )


def g1_train_command(out, tracker, iterations: int, plan=None):
    """`wbm train residual --robot g1_dex3 --algo flashsac` on box_lift at test sizes; no `plan`: planned with the
    shipped inpainting model into `out/plan.npz`."""
    from wbm.commands.residual import TrainResidual

    return TrainResidual.for_robot(
        "g1_dex3", demo=BOX_LIFT, out=out, tracker=tracker, plan=plan, algo="flashsac", flashsac=g1_tiny_flashsac(),
        replay_to_device=False, iterations=iterations, final_eval=False, checkpoint_minutes=1e9,
    )


@contextlib.contextmanager
def least_g1_compile_effort():
    """The G1 job's compiles at XLA's least effort: every compile at -O0 (`least_xla_optimization`), and the
    training init and iteration also without XLA's fusion emitters (`FAST_COMPILE`, given to `train_variants` as
    `wbm train residual` calls it). 2 iterations of 2 envs do not need fast code. Measured (the job in a fresh
    process, empty cache, CPU s user+sys): -O0 alone 368.7 / 398.3, with the emitters off too 313.5 (load 1.7-3.8);
    test_g1_chain.py + test_g1_flashsac.py cold with -n 0 386.4 -> 320.3 (docs/benchmarks.md, "Issue 31, eighth
    pass"). A resume in the same process finds the compiled programs only under the same options: the G1 FlashSAC
    test resumes inside this too."""
    import wbm.residual.train as train
    from xla_effort import FAST_COMPILE, least_xla_optimization

    quick = functools.partial(train.train_variants, compiler_options=FAST_COMPILE)
    with least_xla_optimization(), mock.patch.object(train, "train_variants", quick):
        yield

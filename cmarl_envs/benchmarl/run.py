"""BenchMARL's ``run.py`` with our tasks: ``python -m cmarl_envs.benchmarl.run algorithm=mappo task=cmarl/balance``.

Any of BenchMARL's own overrides work as with its ``run.py`` (``experiment.max_n_frames=...``,
``seed=...``, ``task.max_cycles=...``); ``task=vmas/balance`` and the other families too.
"""

from __future__ import annotations

import sys

from cmarl_envs.benchmarl.task import CONF_DIR  # the package patches TorchRL's names and registers cmarl/<task>


def main(argv: list[str] | None = None) -> None:
    """Run BenchMARL's hydra experiment with our ``conf/`` on hydra's search path."""
    from benchmarl.run import hydra_experiment

    args = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("hydra.searchpath") for a in args):
        # first: hydra's own flags (--cfg job, -m, ...) may end the command line
        args.insert(0, f"hydra.searchpath=[file://{CONF_DIR}]")
    sys.argv = [sys.argv[0], *args]  # hydra.main reads its overrides from sys.argv
    hydra_experiment()


if __name__ == "__main__":
    main()

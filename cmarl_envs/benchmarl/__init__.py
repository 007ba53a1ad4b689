"""Our tasks as BenchMARL's ``cmarl`` task family (the ``benchmarl`` extra).

Importing this module makes BenchMARL 1.5.2 run on the TorchRL installed here
(:mod:`cmarl_envs.benchmarl.compat`) and registers ``cmarl/<task>`` with BenchMARL, so import it
before ``benchmarl``::

    from cmarl_envs.benchmarl import CmarlTask
    task = CmarlTask.BALANCE.get_from_yaml()
"""

from cmarl_envs.benchmarl import compat

compat.patch()

from cmarl_envs.benchmarl.task import CmarlClass, CmarlTask, register, task_yaml  # noqa: E402

register()

__all__ = ["CmarlClass", "CmarlTask", "register", "task_yaml"]

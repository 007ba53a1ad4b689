"""traffic_net_v0: signal control on any SUMO network and route file; see :mod:`cmarl_envs.traffic.grid`.

``cmarl_envs.make("traffic_net", net_file="my.net.xml", route_file="my.rou.xml")`` (or
``cmarl_envs.traffic.grid_v0.parallel_env(net_file=..., route_file=...)``, the same env):
every traffic light with controlled links is an agent, the demand is the route file's,
and the context is only ``sumo_seed``. Without files, a demonstration scenario: the 4x4
netgenerate grid with a fixed flow file (:func:`demo_scenario`).
"""

from __future__ import annotations

import os
from typing import Any

from cmarl_envs.core.base import module_api
from cmarl_envs.traffic.grid import TrafficGridEnv, TrafficGridTask, path_argument
from cmarl_envs.traffic.networks import demo_scenario


class TrafficNetTask(TrafficGridTask):
    """:class:`TrafficGridTask` on a given ``net_file`` and ``route_file`` (both, or neither: the demo)."""

    name = "traffic_net"

    def __init__(
        self,
        num_envs: int,
        net_file: str | os.PathLike | None = None,
        route_file: str | os.PathLike | None = None,
        **kwargs: Any,
    ) -> None:
        net_file = None if net_file is None else path_argument("net_file", net_file)
        route_file = None if route_file is None else path_argument("route_file", route_file)
        if net_file is None and route_file is None:
            net_file, route_file = demo_scenario()
        elif net_file is None:
            raise ValueError(
                "traffic_net needs net_file= with route_file=; for a route file on a generated grid, "
                "use cmarl_envs.make('traffic_grid4x4', route_file=...)"
            )
        super().__init__(num_envs, net_file=net_file, route_file=route_file, **kwargs)


class TrafficNetEnv(TrafficGridEnv):
    __doc__ = TrafficGridEnv.__doc__
    task_class = TrafficNetTask
    metadata = {"render_modes": ["rgb_array"], "name": "traffic_net_v0", "render_fps": 4}


task_class = TrafficNetTask
parallel_env, env, raw_env = module_api(TrafficNetEnv)

__all__ = ["env", "parallel_env", "raw_env", "task_class"]

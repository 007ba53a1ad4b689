"""Issue 28, traffic: broken scenarios, bad numbers, malformed nets and path types get our errors.

* a scenario in which nothing can depart (the net file as the route file, a route file of
  unknown elements, a ``begin_time`` after the last departure) is a :class:`SumoError`
  naming the route file, not an empty simulation; a lane of length 0 or below is refused
  with the net;
* ``begin_time``, ``delta_time``, ``min_green``, ``yellow_time`` = inf or NaN and a
  ``max_cycles`` beyond SUMO's clock are errors naming the argument;
* a net file with an unreadable lane length, junction position or link index, or with an
  edge or connection pointing at what the file does not define, is a :class:`SumoError`
  naming the file and the element, not a bare ``ValueError``/``KeyError``;
* ``net_file``/``route_file`` that are no ``str`` path are a ``TypeError`` naming the argument;
* ``env.context`` passes back to ``reset`` on ``traffic_net``.
"""

from __future__ import annotations

import gzip
import math
import pathlib
import re

import numpy as np
import pytest

pytest.importorskip("libsumo")

import cmarl_envs  # noqa: E402
from cmarl_envs.traffic import _sumo, grid_v0, net_v0  # noqa: E402
from cmarl_envs.traffic._sumo import SumoError  # noqa: E402
from cmarl_envs.traffic.grid import MAX_SIMULATED_SECONDS  # noqa: E402
from cmarl_envs.traffic.networks import read_network  # noqa: E402

pytestmark = pytest.mark.sumo


def _first_step(env) -> None:
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})


# ------------------------------------------------------------- scenarios where nothing departs
def test_the_net_file_as_the_route_file_is_refused_naming_it(custom_net):
    net, _ = custom_net
    env = net_v0.parallel_env(net_file=net, route_file=net, max_cycles=4)
    with pytest.raises(SumoError, match=rf"no vehicle can depart from the route file {re.escape(repr(net))}") as e:
        _first_step(env)
    assert "found <net> (a net file?)" in str(e.value)
    env.close()


def test_a_route_file_of_unknown_elements_is_refused_naming_it(custom_net, tmp_path):
    net, _ = custom_net
    odd = tmp_path / "odd.rou.xml"
    odd.write_text('<routes>\n    <car id="x" from="WA" to="BE"/>\n    <truck id="y"/>\n</routes>\n')
    env = net_v0.parallel_env(net_file=net, route_file=str(odd), max_cycles=4)
    with pytest.raises(SumoError, match=r"defines no vehicle, trip, flow, person or container") as e:
        _first_step(env)
    assert repr(str(odd)) in str(e.value) and "1 <car>, 1 <truck>" in str(e.value)
    env.close()


def test_a_begin_time_after_the_last_departure_is_refused_at_once(custom_net):
    net, routes = custom_net  # flows from 0 to 3600 s
    env = net_v0.parallel_env(net_file=net, route_file=routes, max_cycles=4, begin_time=10**12)
    # before SUMO loads the routes: SUMO would spend hours catching up to --begin 10**12
    with pytest.raises(SumoError, match=r"none of its 3 flow\(s\) can depart at or after begin_time=1000000000000 s"):
        _first_step(env)
    env.close()
    late = net_v0.parallel_env(net_file=net, route_file=routes, max_cycles=2, begin_time=3000)
    _first_step(late)  # still inside the flows: accepted
    late.close()


@pytest.mark.parametrize("length", ["0", "-5", "0.0"])
def test_a_lane_without_positive_length_is_refused_with_the_net(custom_net, tmp_path, length):
    net, routes = custom_net
    text = pathlib.Path(net).read_text()
    bad = tmp_path / "short.net.xml"
    bad.write_text(re.sub(r'(<lane id="WA_0"[^>]*?length=")[^"]*"', rf"\g<1>{length}\"", text, count=1))
    assert bad.read_text() != text
    with pytest.raises(SumoError, match=r"net_file '.*short\.net\.xml': lane 'WA_0' must have length = a finite "):
        net_v0.parallel_env(net_file=str(bad), route_file=routes)


def test_what_counts_as_a_departure(tmp_path):
    def verdict(body: str, begin: int = 0, name: str = "r.rou.xml") -> str:
        path = tmp_path / name
        data = f"<routes>\n{body}\n</routes>\n".encode()
        path.write_bytes(gzip.compress(data, mtime=0) if name.endswith(".gz") else data)
        return _sumo._departure_complaint(str(path), begin)

    route = '<route id="r" edges="WA AB"/>'
    seven = f'{route}<vehicle id="v" route="r" depart="7:00:00"/>'
    assert verdict(seven, 25200) == ""
    assert "1 vehicle(s) can depart at or after begin_time=25201 s" in verdict(seven, 25201)
    assert verdict('<trip id="t" from="WA" to="AB" depart="triggered"/>', 10**6) == "", "special departures count"
    assert verdict('<flow id="f" from="WA" to="AB" begin="0" period="5"/>', 10**6) == "", "a flow without an end"
    assert "1 flow(s)" in verdict('<flow id="f" from="WA" to="AB" end="100" number="0"/>')
    assert verdict('<interval begin="0" end="500"><flow id="f" from="WA" to="AB" number="3"/></interval>', 400) == ""
    assert "ends) at 500 s" in verdict('<interval begin="0" end="500"><flow id="f" from="WA" to="AB"/></interval>', 600)
    assert verdict('<include href="more.rou.xml"/>') == "", "another file's demand is SUMO's to judge"
    assert verdict('<person id="p" depart="0"><walk edges="WA"/></person>', name="p.rou.xml.gz") == ""
    assert "defines no vehicle" in verdict(f'{route}<vType id="car"/>', name="defs.rou.xml.gz")
    (tmp_path / "broken.rou.xml").write_text("<routes><vehicle")
    assert _sumo._departure_complaint(str(tmp_path / "broken.rou.xml"), 0) == "", "not XML: SUMO's check speaks"


def test_a_task_that_inserts_its_own_vehicles_keeps_a_definitions_only_route_file(custom_net, tmp_path):
    """The CityFlow cities' way: routes and types in the file, vehicles added at run time."""
    net, _ = custom_net
    defs = tmp_path / "defs.rou.xml"
    defs.write_text('<routes>\n    <vType id="car"/>\n    <route id="r0" edges="WA AB BE"/>\n</routes>\n')

    class OwnVehicles(grid_v0.TrafficGridEnv.task_class):
        def _insert_vehicles(self, t1: float) -> None:
            if self.next_vehicle == 0:
                self.sim.add_vehicles(["v0", "v1"], ["r0", "r0"], [0.0, 2.0], ["car", "car"])
                self.next_vehicle = 2

    class OwnEnv(grid_v0.TrafficGridEnv):
        task_class = OwnVehicles

    env = OwnEnv(net_file=net, route_file=str(defs), max_cycles=3)
    _first_step(env)
    assert env.task.sim.api.simulation.getDepartedNumber() == 2
    env.close()
    plain = grid_v0.parallel_env(net_file=net, route_file=str(defs), max_cycles=3)
    with pytest.raises(SumoError, match="defines no vehicle"):
        _first_step(plain)  # the same file as the demand itself: nothing would ever drive
    plain.close()


# ---------------------------------------------------------------------------------- numbers
@pytest.mark.parametrize("key", ["begin_time", "delta_time", "min_green", "yellow_time"])
@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, np.float64("nan")])
def test_non_finite_seconds_name_the_argument(custom_net, key, value):
    net, routes = custom_net
    with pytest.raises(ValueError, match=rf"^{key} must be a whole number of seconds >= [01], got -?(inf|nan)$"):
        net_v0.parallel_env(net_file=net, route_file=routes, **{key: value})


def test_a_max_cycles_beyond_the_clock_names_it(custom_net):
    net, routes = custom_net
    with pytest.raises(ValueError, match=r"^max_cycles must be at most 1801439850948 \(episodes end by"):
        net_v0.parallel_env(net_file=net, route_file=routes, max_cycles=2**70)
    with pytest.raises(ValueError, match=r"^max_cycles must be at most 1801439850748 .*begin_time=1000 "):
        net_v0.parallel_env(net_file=net, route_file=routes, max_cycles=2**60, begin_time=1000)
    with pytest.raises(ValueError, match=r"^begin_time must be at most 9007199254740 s"):
        net_v0.parallel_env(net_file=net, route_file=routes, begin_time=MAX_SIMULATED_SECONDS + 1)
    with pytest.raises(ValueError, match=r"^max_cycles must be at most 518400 with generated demand"):
        cmarl_envs.make("traffic_grid3x4", max_cycles=2**70 // 2**60 * 10**3)
    with pytest.raises(ValueError, match=r"^max_cycles must be at most 43200 with generated demand .*delta_time=60"):
        cmarl_envs.make("traffic_grid3x4", max_cycles=43201, delta_time=60)
    cmarl_envs.make("traffic_grid3x4", max_cycles=43200, delta_time=60).close()  # 30 days: still built


def test_a_city_max_cycles_beyond_the_clock_names_it(tmp_path):
    """The CityFlow cities share the check (through the task's ``horizon_steps``)."""
    from cityflow_files import write_dataset

    roadnet, flow = write_dataset(tmp_path)
    with pytest.raises(ValueError, match=r"^max_cycles must be at most 1801439850948 \(episodes end by"):
        cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=2**70)
    env = cmarl_envs.make("traffic_cityflow", roadnet_file=roadnet, flow_file=flow, max_cycles=4)
    _first_step(env)  # its route file defines routes and types only: still accepted
    assert env.task.horizon_steps == 4
    env.close()


def test_yellow_time_may_equal_delta_time(custom_net):
    net, routes = custom_net
    env = net_v0.parallel_env(net_file=net, route_file=routes, max_cycles=3, delta_time=4, yellow_time=4.0)
    assert env.task.yellow_time == env.task.delta_time == 4
    env.close()
    with pytest.raises(ValueError, match="yellow_time=5 must not be longer than delta_time=4"):
        net_v0.parallel_env(net_file=net, route_file=routes, delta_time=4, yellow_time=5)


# ------------------------------------------------------------------------- malformed net files
def _edit_first(pattern: str, replace: str):
    def edit(text: str) -> str:
        out = re.sub(pattern, replace, text, count=1)
        assert out != text, pattern
        return out

    return edit


MALFORMED = {
    "lane length abc": (
        _edit_first(r'(<lane id="WA_0"[^>]*?length=")[^"]*"', r'\g<1>abc"'),
        r"lane 'WA_0' must have length = a finite number > 0, got length='abc'",
    ),
    "lane length missing": (
        _edit_first(r'(<lane id="WA_0"[^>]*?) length="[^"]*"', r"\g<1>"),
        r"lane 'WA_0' must have length = a finite number > 0, got no 'length' attribute",
    ),
    "lane length nan": (
        _edit_first(r'(<lane id="WA_0"[^>]*?length=")[^"]*"', r'\g<1>nan"'),
        r"lane 'WA_0' must have length = a finite number > 0, got length='nan'",
    ),
    "junction x abc": (
        _edit_first(r'(<junction id="A"[^>]*? x=")[^"]*"', r'\g<1>abc"'),
        r"junction 'A' must have x = a finite number, got x='abc'",
    ),
    "junction y missing": (
        _edit_first(r'(<junction id="B"[^>]*?) y="[^"]*"', r"\g<1>"),
        r"junction 'B' must have y = a finite number, got no 'y' attribute",
    ),
    "linkIndex x": (
        _edit_first(r'(<connection from="WA"[^>]*?linkIndex=")[^"]*"', r'\g<1>x"'),
        r"connection from='WA' to='.*' of traffic light 'A' must have linkIndex = a whole number >= 0, got "
        r"linkIndex='x'",
    ),
    "edge from an unknown junction": (
        _edit_first(r'(<edge id="WA" from=")W"', r'\g<1>nowhere"'),
        r"edge 'WA' has from='nowhere', a junction the file does not define",
    ),
    "connection from a missing edge": (
        _edit_first(r'<connection from="WA"([^>]*? tl=)', r'<connection from="ghost"\g<1>'),
        r"connection from='ghost' to='.*' of traffic light 'A' uses lane 'ghost_\d', which the file does not define",
    ),
    "phase without a state": (
        _edit_first(r'(<phase duration="[^"]*") state="[^"]*"', r"\g<1>"),
        r"a phase of traffic light 'A' has no state attribute",
    ),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_a_malformed_net_is_a_sumo_error_naming_the_file_and_element(custom_net, tmp_path, case):
    net, routes = custom_net
    edit, message = MALFORMED[case]
    bad = tmp_path / "malformed.net.xml"
    bad.write_text(edit(pathlib.Path(net).read_text()))
    where = re.escape(f"net_file {str(bad)!r}: ")
    with pytest.raises(SumoError, match=where + message):
        read_network(str(bad))
    with pytest.raises(SumoError, match=where + message):
        net_v0.parallel_env(net_file=bad, route_file=routes)


# ------------------------------------------------------------------------------------ paths
@pytest.mark.parametrize("key", ["net_file", "route_file"])
@pytest.mark.parametrize("value", [123, b"n.net.xml", 1.5, ["n.net.xml"]], ids=["int", "bytes", "float", "list"])
def test_a_path_that_is_no_str_is_a_type_error_naming_it(custom_net, key, value):
    net, routes = custom_net
    given = {"net_file": net, "route_file": routes, key: value}
    with pytest.raises(TypeError, match=rf"^{key} must be a path \(a str or os.PathLike, not bytes\), got "):
        cmarl_envs.make("traffic_net", **given)
    if key == "route_file":
        with pytest.raises(TypeError, match=r"^route_file must be a path"):
            cmarl_envs.make("traffic_grid3x4", route_file=value)
        with pytest.raises(TypeError, match=r"^route_file must be a path"):
            cmarl_envs.make("traffic_net", route_file=value)  # without net_file: the type comes first


def test_pathlike_paths_work_and_bytes_pathlikes_do_not(custom_net):
    net, routes = custom_net

    class BytesPath:
        def __fspath__(self) -> bytes:
            return net.encode()

    env = cmarl_envs.make("traffic_net", net_file=pathlib.Path(net), route_file=pathlib.Path(routes), max_cycles=2)
    _first_step(env)
    env.close()
    with pytest.raises(TypeError, match=r"^net_file must be a path .*\(BytesPath\)"):
        cmarl_envs.make("traffic_net", net_file=BytesPath(), route_file=routes)
    with pytest.raises(TypeError, match=r"^net_file must be a str path, got 5 \(int\)"):
        read_network(5)
    with pytest.raises(FileNotFoundError, match="is not a file"):
        read_network(str(pathlib.Path(net).parent))


# ------------------------------------------------------------------------- context round trip
def test_the_route_file_context_passes_back_to_reset(custom_net):
    net, routes = custom_net
    env = cmarl_envs.make("traffic_net", net_file=net, route_file=routes, max_cycles=6)
    try:
        env.reset(seed=4)
        context = env.context
        first = env.step({a: 0 for a in env.agents})[0]
        env.reset(seed=9, options={"context": context})
        assert env.context == context
        again = env.step({a: 0 for a in env.agents})[0]
        assert all(np.array_equal(first[a], again[a]) for a in first), "the same episode"
    finally:
        env.close()

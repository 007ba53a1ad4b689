"""A small hand-made SUMO scenario: a 4-way signal A (4 greens) beside a T-junction signal B (3 greens)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

NODES = """<nodes>
  <node id="A" x="0" y="0" type="traffic_light"/>
  <node id="B" x="200" y="0" type="traffic_light"/>
  <node id="W" x="-200" y="0" type="priority"/>
  <node id="S" x="0" y="-200" type="priority"/>
  <node id="N" x="0" y="200" type="priority"/>
  <node id="E" x="400" y="0" type="priority"/>
  <node id="T" x="200" y="-200" type="priority"/>
</nodes>
"""
#: (id, from, to, lanes); every road both ways
ROADS = [("W", "A", 2), ("S", "A", 1), ("N", "A", 1), ("A", "B", 2), ("E", "B", 2), ("T", "B", 1)]
#: W -> E through both signals, N -> S through A only, T -> W through B then A
ROUTES = """<routes>
    <flow id="we" from="WA" to="BE" begin="0" end="3600" period="{we}" departLane="best" departSpeed="max"/>
    <flow id="ns" from="NA" to="AS" begin="0" end="3600" period="{ns}" departLane="best" departSpeed="max"/>
    <flow id="tw" from="TB" to="AW" begin="0" end="3600" period="{tw}" departLane="best" departSpeed="max"/>
</routes>
"""


def write_routes(path: Path, we: float = 4.0, ns: float = 6.0, tw: float = 8.0) -> Path:
    """A route file of three flows, one vehicle every ``we``/``ns``/``tw`` seconds."""
    path.write_text(ROUTES.format(we=we, ns=ns, tw=tw))
    return path


@pytest.fixture(scope="session")
def custom_net(tmp_path_factory) -> tuple[str, str]:
    """``(net_file, route_file)`` of the two-signal scenario, built with netconvert."""
    import sumo

    d = tmp_path_factory.mktemp("custom_net")
    (d / "n.nod.xml").write_text(NODES)
    edges = ["<edges>"]
    for a, b, lanes in ROADS:
        for x, y in ((a, b), (b, a)):
            edges.append(f'  <edge id="{x}{y}" from="{x}" to="{y}" numLanes="{lanes}" speed="13.89"/>')
    edges.append("</edges>")
    (d / "n.edg.xml").write_text("\n".join(edges) + "\n")
    netconvert = os.path.join(sumo.SUMO_HOME, "bin", "netconvert")
    cmd = [netconvert, "-n", "n.nod.xml", "-e", "n.edg.xml", "--tls.layout", "incoming", "--no-turnarounds", "true"]
    subprocess.run([*cmd, "--no-warnings", "true", "-o", "n.net.xml"], cwd=d, check=True, capture_output=True)
    return str(d / "n.net.xml"), str(write_routes(d / "n.rou.xml"))

"""Regenerate the bundled SIMULATED highD- and NGSIM-format recordings with SUMO.

Run ``python -m epn_lightning.sim.simulate --preset all`` (needs the ``sim`` extra). Each preset
builds a small network, runs ``sumo`` once with floating-car-data (FCD) output restricted to the
observed road section, and converts the FCD table to the raw file formats (see ``writers``).
The same seed gives byte-identical files.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.sim import writers

SAMPLE_DATA_DIR = Path(__file__).resolve().parent.parent / "sample_data"
NGSIM_LANE_WIDTH_M = 3.6576  # 12 ft
HIGHD_LANE_WIDTH_M = 3.75


@dataclass(frozen=True)
class VehicleType:
    """One SUMO vType; `vclass` uses the canonical codes (1 moto, 2 car, 3 truck)."""

    name: str
    vclass: int
    length: float  # m
    width: float  # m
    probability: float
    max_speed: float  # m/s
    speed_factor: str  # SUMO distribution string
    params: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Demand:
    """Flows (vehicles per hour) on each route during [begin, end) seconds of simulated time."""

    begin: float
    end: float
    vph: dict[str, float]


@dataclass(frozen=True)
class Brakers:
    """Extra vehicles that brake hard at a random place in the view to a random low speed, hold it
    over a short zone and re-accelerate (SUMO waypoints), departing as a Poisson stream per route."""

    vph: float  # per route in `routes`
    routes: tuple[str, ...]  # keys of BRAKE_EDGES
    speed: tuple[float, float] = (1.0, 12.0)  # m/s, uniform: the speed held in the slow zone
    start_m: tuple[float, float] = (620.0, 860.0)  # slow zone start, metres along the stop edge
    zone_m: tuple[float, float] = (10.0, 60.0)  # slow zone length


@dataclass(frozen=True)
class Preset:
    """Everything that defines one simulated recording."""

    name: str
    kind: str  # "highd" | "ngsim"
    step_length: float  # s; 0.04 = 25 Hz, 0.1 = 10 Hz
    warmup_s: float  # simulated before recording starts
    duration_s: float  # recorded
    demand: tuple[Demand, ...]
    out_subdir: str
    bottleneck_lanes: int = 3  # NGSIM: main lanes left after the drop downstream of the view
    seed: int = 42  # SUMO seed when none is given
    highd_bottleneck: bool = False  # highD: on-ramp merge and a 4 -> 2 lane drop after the view
    brakers: Brakers | None = None


_CAR_PARAMS = {
    "lcSublane": "1.0",
    "lcSpeedGain": "2.0",
    "lcKeepRight": "1.5",
    "lcAssertive": "1.2",
    "latAlignment": "center",
    "accel": "2.6",
    "decel": "4.5",
    "sigma": "0.2",
    "tau": "1.0",
}
_TRUCK_PARAMS = {
    "lcSublane": "1.0",
    "lcSpeedGain": "0.6",
    "lcKeepRight": "6.0",
    "latAlignment": "center",
    "accel": "1.0",
    "decel": "4.0",
    "sigma": "0.1",
    "tau": "1.2",
}

_HIGHD_CAR = {**_CAR_PARAMS, "lcSpeedGain": "4.0"}  # overtake eagerly in busy traffic
HIGHD_TYPES: tuple[VehicleType, ...] = (
    *(
        VehicleType(f"car{i}", 2, length, width, 0.83 / 4, 50.0, "normc(0.92,0.11,0.65,1.3)", _HIGHD_CAR)
        for i, (length, width) in enumerate([(4.2, 1.8), (4.6, 1.85), (4.9, 1.95), (5.3, 2.0)])
    ),
    *(
        VehicleType(f"truck{i}", 3, length, 2.5, 0.17 / 3, 27.0, "normc(0.68,0.04,0.6,0.75)", _TRUCK_PARAMS)
        for i, length in enumerate([11.5, 16.5, 18.5])
    ),
)

_NGSIM_CAR = {**_CAR_PARAMS, "sigma": "0.5", "tau": "1.2", "lcSpeedGain": "1.5", "lcKeepRight": "0.3"}
_NGSIM_TRUCK = {**_TRUCK_PARAMS, "sigma": "0.4", "lcKeepRight": "1.0"}
NGSIM_TYPES: tuple[VehicleType, ...] = (
    VehicleType("moto", 1, 2.2, 0.9, 0.01, 40.0, "normc(1.0,0.1,0.7,1.3)", _NGSIM_CAR),
    *(
        VehicleType(f"car{i}", 2, length, width, 0.96 / 4, 40.0, "normc(1.0,0.1,0.7,1.3)", _NGSIM_CAR)
        for i, (length, width) in enumerate([(4.0, 1.75), (4.5, 1.8), (4.9, 1.9), (5.5, 2.0)])
    ),
    *(
        VehicleType(f"truck{i}", 3, length, 2.5, 0.03 / 2, 28.0, "normc(0.9,0.05,0.7,1.0)", _NGSIM_TRUCK)
        for i, length in enumerate([10.0, 15.0])
    ),
)


def _ngsim_demand(total_s: float, scale: float) -> tuple[Demand, ...]:
    """Three phases: free flow, peak (a queue forms at the downstream lane drop), recovery."""
    shares = {"main_main": 0.86, "main_off": 0.05, "ramp_main": 0.07, "ramp_off": 0.02}
    phases = ((0.0, 0.3, 4800.0), (0.3, 0.55, 8600.0), (0.55, 1.0, 4600.0))
    return tuple(
        Demand(a * total_s, b * total_s, {r: scale * vph * s for r, s in shares.items()})
        for a, b, vph in phases
    )


def _highd_interaction_demand(total_s: float) -> tuple[Demand, ...]:
    """Per direction: light, then above the downstream lane drop's capacity (queues and shock
    waves reach the view), then light again while the queue dissolves."""
    phases = ((0.0, 0.35, 2200.0, 150.0), (0.35, 0.7, 3800.0, 400.0), (0.7, 1.0, 2000.0, 100.0))
    return tuple(
        Demand(a * total_s, b * total_s, {"east": main, "west": main, "ramp_east": ramp, "ramp_west": ramp})
        for a, b, main, ramp in phases
    )


_HIGHD_PRESET = Preset(
    "highd",
    "highd",
    0.04,
    60.0,
    270.0,
    (Demand(0.0, 1e9, {"east": 4400.0, "west": 4000.0}),),  # busy: ~1400 veh/h/lane
    "highd",
)
PRESETS: dict[str, Preset] = {
    "highd": _HIGHD_PRESET,
    "ngsim": Preset("ngsim", "ngsim", 0.1, 120.0, 600.0, _ngsim_demand(720.0, 1.0), "ngsim"),
    "ngsim-large": Preset(
        "ngsim-large",
        "ngsim",
        0.1,
        120.0,
        900.0,
        _ngsim_demand(1020.0, 1.4),
        "ngsim-large",
        bottleneck_lanes=3,
    ),
    # Evaluation only (`data=highd_sim_eval` makes every vehicle a test vehicle): the bundled
    # recording's road and traffic, twice as long, another seed, so no vehicle in common.
    "highd-eval": replace(
        _HIGHD_PRESET, name="highd-eval", duration_s=540.0, out_subdir="highd-eval", seed=7
    ),
    # Interaction-rich: queues from a downstream bottleneck, and hard brakers in the view.
    "highd-interaction": Preset(
        "highd-interaction",
        "highd",
        0.04,
        90.0,
        210.0,
        _highd_interaction_demand(300.0),
        "highd-interaction",
        highd_bottleneck=True,
        brakers=Brakers(150.0, ("east", "west")),
    ),
    "ngsim-interaction": Preset(
        "ngsim-interaction",
        "ngsim",
        0.1,
        120.0,
        270.0,
        _ngsim_demand(390.0, 1.0),
        "ngsim-interaction",
        brakers=Brakers(500.0, ("main_main",), start_m=(120.0, 330.0)),
    ),
}
COMMITTED_PRESETS = ("highd", "ngsim", "highd-interaction", "ngsim-interaction")

# Geometry (SUMO coordinates, metres; normalisation of offsets is disabled so these hold).
HIGHD_ROAD_M = 1400.0
HIGHD_OBS_M = (490.0, 910.0)  # observed x-range: the drone's view, 420 m
HIGHD_MEDIAN_M = 2.0
HIGHD_BOTTLENECK_X = (0.0, 1000.0, 1250.0, 1700.0)  # east: view edge, merge, lane drop, end
HIGHD_RAMP_SHAPE = ((800.0, -90.0), (945.0, -60.0), (1000.0, -1.0))  # east on-ramp, outside the view
NGSIM_OBS_M = (-60.0, 580.0)  # observed x-range: 640 m = 2100 ft
NGSIM_MERGE_X, NGSIM_DIVERGE_X, NGSIM_DROP_X, NGSIM_END_X = 0.0, 450.0, 700.0, 1100.0


def sumo_binary(name: str = "sumo") -> Path:
    """Path of a SUMO executable from the `eclipse-sumo` package (or PATH)."""
    try:
        import sumo  # the eclipse-sumo package

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.exists():
            return candidate
    except ImportError:
        pass
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"'{name}' not found: install the sim extra (eclipse-sumo==1.28.0)")
    return Path(found)


def _vtypes_xml(types: tuple[VehicleType, ...]) -> str:
    rows = []
    for t in types:
        attrs = " ".join(f'{k}="{v}"' for k, v in sorted(t.params.items()))
        vclass = {1: "motorcycle", 2: "passenger", 3: "truck"}[t.vclass]
        max_lat = "0.6" if t.vclass == 3 else "1.0"
        rows.append(
            f'  <vType id="{t.name}" vClass="{vclass}" length="{t.length}" width="{t.width}" '
            f'maxSpeed="{t.max_speed}" speedFactor="{t.speed_factor}" maxSpeedLat="{max_lat}" '
            f'probability="{t.probability:.6f}" {attrs}/>'
        )
    return '<vTypeDistribution id="mix">\n' + "\n".join(rows) + "\n</vTypeDistribution>\n"


def _braker_vehicles(preset: Preset, rng: np.random.Generator) -> list[tuple[float, str]]:
    """(depart, <vehicle> XML) of the preset's brakers: Poisson departures per route, each with one
    waypoint on a random lane of its stop edge (it departs in the matching lane)."""
    b = preset.brakers
    if b is None:
        return []
    end = preset.warmup_s + preset.duration_s
    out = []
    for rid in b.routes:
        edge, offset, lanes = BRAKE_EDGES[rid]
        depart = float(rng.exponential(3600.0 / b.vph))
        k = 0
        while depart < end:
            lane = int(rng.integers(lanes))
            start = float(rng.uniform(*b.start_m))
            zone = float(rng.uniform(*b.zone_m))
            speed = float(rng.uniform(*b.speed))
            out.append(
                (
                    depart,
                    f'<vehicle id="brake_{rid}.{k}" type="mix" route="{rid}" depart="{depart:.2f}" '
                    f'departLane="{lane}" departSpeed="desired" departPosLat="center">\n'
                    f'  <stop lane="{edge}_{lane + offset}" startPos="{start:.1f}" '
                    f'endPos="{start + zone:.1f}" speed="{speed:.2f}"/>\n</vehicle>\n',
                )
            )
            depart += float(rng.exponential(3600.0 / b.vph))
            k += 1
    return out


def demand_periods(preset: Preset) -> list[Demand]:
    """The preset's demand over its whole run (warm-up and recording): the profile as given, and
    repeated after its last end as often as a longer `duration_s` needs (so a longer recording
    has more of the same traffic, not an empty road), each window cut at the run's end."""
    end = preset.warmup_s + preset.duration_s
    span = max(d.end for d in preset.demand)
    windows: list[Demand] = []
    offset = 0.0
    while offset < end:
        for d in preset.demand:
            begin, stop = d.begin + offset, min(d.end + offset, end)
            if stop > begin:
                windows.append(Demand(begin, stop, d.vph))
        offset += span
    return windows


def _routes_xml(types: tuple[VehicleType, ...], routes: dict[str, str], preset: Preset, seed: int) -> str:
    parts = ["<routes>\n", _vtypes_xml(types)]
    parts += [f'<route id="{rid}" edges="{edges}"/>\n' for rid, edges in routes.items()]
    flows = []
    for k, d in enumerate(demand_periods(preset)):
        begin, stop = d.begin, d.end
        for rid, vph in d.vph.items():
            if stop > begin and vph > 0:
                lane = "best" if rid.startswith("ramp") else "random"
                flows.append(
                    (
                        begin,
                        f'<flow id="{rid}.{k}" type="mix" route="{rid}" begin="{begin:.2f}" '
                        f'end="{stop:.2f}" vehsPerHour="{vph:.1f}" departLane="{lane}" '
                        f'departSpeed="desired" departPosLat="center"/>\n',
                    )
                )
    flows += _braker_vehicles(preset, np.random.default_rng(seed))
    parts += [f for _, f in sorted(flows, key=lambda p: p[0])]
    parts.append("</routes>\n")
    return "".join(parts)


def _highd_network() -> tuple[str, str, str]:
    """(nodes, edges, connections) of two 3-lane carriageways, east below and west above."""
    half = HIGHD_MEDIAN_M / 2
    nodes = (
        f'<nodes>\n  <node id="e0" x="0" y="{-half}"/>\n  <node id="e1" x="{HIGHD_ROAD_M}" y="{-half}"/>\n'
        f'  <node id="w0" x="{HIGHD_ROAD_M}" y="{half}"/>\n  <node id="w1" x="0" y="{half}"/>\n</nodes>\n'
    )
    common = f'numLanes="3" speed="36.11" width="{HIGHD_LANE_WIDTH_M}" spreadType="right"'
    edges = (
        f'<edges>\n  <edge id="east" from="e0" to="e1" {common}/>\n'
        f'  <edge id="west" from="w0" to="w1" {common}/>\n</edges>\n'
    )
    return nodes, edges, "<connections/>\n"


def _mirrored(point: tuple[float, float], direction: str) -> tuple[float, float]:
    """An east-carriageway point, or for "west" its mirror image about the view's centre."""
    x, y = point
    return (x, y) if direction == "east" else (HIGHD_ROAD_M - x, -y)


def _highd_bottleneck_network() -> tuple[str, str, str]:
    """The 3 + 3-lane carriageways of `_highd_network` over the view; after it each continues into
    an on-ramp merge (4 lanes) and a lane drop to 2 lanes. West mirrors east."""
    nodes, edges, cons = ["<nodes>"], ["<edges>"], ["<connections>"]
    c = f'width="{HIGHD_LANE_WIDTH_M}" spreadType="right"'
    for d in ("east", "west"):
        pts = {f"{d}{i}": _mirrored((x, -HIGHD_MEDIAN_M / 2), d) for i, x in enumerate(HIGHD_BOTTLENECK_X)}
        pts[f"{d}_r"] = _mirrored(HIGHD_RAMP_SHAPE[0], d)
        nodes += [f'  <node id="{n}" x="{x:g}" y="{y:g}"/>' for n, (x, y) in pts.items()]
        for i, (eid, lanes) in enumerate(((d, 3), (f"{d}_merge", 4), (f"{d}_drop", 2))):
            edges.append(
                f'  <edge id="{eid}" from="{d}{i}" to="{d}{i + 1}" numLanes="{lanes}" speed="36.11" {c}/>'
            )
        shape = _shape([_mirrored(p, d) for p in HIGHD_RAMP_SHAPE])
        edges.append(
            f'  <edge id="ramp_{d}" from="{d}_r" to="{d}1" numLanes="1" speed="22.22" {c} shape="{shape}"/>'
        )
        links = [(f"ramp_{d}", f"{d}_merge", 0, 0)]
        links += [(d, f"{d}_merge", i, i + 1) for i in range(3)]
        links += [(f"{d}_merge", f"{d}_drop", a, b) for a, b in ((0, 0), (1, 0), (2, 1), (3, 1))]
        cons += [f'  <connection from="{a}" to="{b}" fromLane="{i}" toLane="{j}"/>' for a, b, i, j in links]
    nodes.append("</nodes>")
    edges.append("</edges>")
    cons.append("</connections>")
    return "\n".join(nodes) + "\n", "\n".join(edges) + "\n", "\n".join(cons) + "\n"


def _shape(points: list[tuple[float, float]]) -> str:
    """SUMO shape attribute ("x,y x,y ..."), x as given, y with 3 decimals."""
    return " ".join(f"{x},{y:.3f}" for x, y in points)


_DROPS = {  # (lane of main_out, lane of main_end) at the lane drop; lane 0 = rightmost
    3: [(0, 0), (1, 0), (2, 1), (3, 2), (4, 2)],
    4: [(0, 0), (1, 0), (2, 1), (3, 2), (4, 3)],
}


def _ngsim_network(bottleneck_lanes: int) -> tuple[str, str, str]:
    """US-101-like: 5 main lanes, on-ramp -> auxiliary lane -> off-ramp, a lane drop after the view."""
    w = NGSIM_LANE_WIDTH_M
    aux_left = -5 * w  # left border of the auxiliary lane (the main road's left edge is y = 0)
    m, dv, dr, e = NGSIM_MERGE_X, NGSIM_DIVERGE_X, NGSIM_DROP_X, NGSIM_END_X
    nodes = (
        "<nodes>\n"
        f'  <node id="A" x="-500" y="0"/>\n  <node id="B" x="{m}" y="0"/>\n'
        f'  <node id="C" x="{dv}" y="0"/>\n  <node id="D" x="{dr}" y="0"/>\n'
        f'  <node id="E" x="{e}" y="0"/>\n'
        f'  <node id="R" x="-400" y="{aux_left - 40}"/>\n'
        f'  <node id="F" x="{dv + 300}" y="{aux_left - 45}"/>\n'
        "</nodes>\n"
    )
    c = f'speed="29.06" width="{w}" spreadType="right"'
    ramp_shape = _shape([(-400, aux_left - 40), (-170, aux_left - 6), (-90, aux_left), (m, aux_left)])
    off_shape = _shape(
        [(dv, aux_left), (dv + 110, aux_left), (dv + 180, aux_left - 8), (dv + 300, aux_left - 45)]
    )
    edges = (
        "<edges>\n"
        f'  <edge id="main_in" from="A" to="B" numLanes="5" {c}/>\n'
        f'  <edge id="aux" from="B" to="C" numLanes="6" {c}/>\n'
        f'  <edge id="main_out" from="C" to="D" numLanes="5" {c}/>\n'
        f'  <edge id="main_end" from="D" to="E" numLanes="{bottleneck_lanes}" {c}/>\n'
        f'  <edge id="ramp_in" from="R" to="B" numLanes="1" speed="20" width="{w}" spreadType="right" '
        f'shape="{ramp_shape}"/>\n'
        f'  <edge id="off_ramp" from="C" to="F" numLanes="1" speed="20" width="{w}" spreadType="right" '
        f'shape="{off_shape}"/>\n'
        "</edges>\n"
    )
    cons = ['  <connection from="ramp_in" to="aux" fromLane="0" toLane="0"/>']
    cons += [f'  <connection from="main_in" to="aux" fromLane="{i}" toLane="{i + 1}"/>' for i in range(5)]
    cons += ['  <connection from="aux" to="off_ramp" fromLane="0" toLane="0"/>']
    cons += [f'  <connection from="aux" to="main_out" fromLane="{i + 1}" toLane="{i}"/>' for i in range(5)]
    drop = _DROPS[bottleneck_lanes]  # the bottleneck behind the view
    cons += [f'  <connection from="main_out" to="main_end" fromLane="{a}" toLane="{b}"/>' for a, b in drop]
    return nodes, edges, "<connections>\n" + "\n".join(cons) + "\n</connections>\n"


NGSIM_ROUTES = {
    "main_main": "main_in aux main_out main_end",
    "main_off": "main_in aux off_ramp",
    "ramp_main": "ramp_in aux main_out main_end",
    "ramp_off": "ramp_in aux off_ramp",
}
HIGHD_ROUTES = {"east": "east", "west": "west"}
HIGHD_BOTTLENECK_ROUTES = {
    "east": "east east_merge east_drop",
    "west": "west west_merge west_drop",
    "ramp_east": "ramp_east east_merge east_drop",
    "ramp_west": "ramp_west west_merge west_drop",
}
BRAKE_EDGES = {  # route -> (edge of the waypoint, its lane = departure lane + offset, lanes to draw from)
    "east": ("east", 0, 3),
    "west": ("west", 0, 3),
    "main_main": ("aux", 1, 5),
}


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def build_network(
    kind: str, workdir: Path, bottleneck_lanes: int = 3, highd_bottleneck: bool = False
) -> Path:
    """Write the plain-XML network of `kind` and compile it with netconvert; return the .net.xml."""
    if kind == "highd":
        nodes, edges, cons = _highd_bottleneck_network() if highd_bottleneck else _highd_network()
    else:
        nodes, edges, cons = _ngsim_network(bottleneck_lanes)
    net = workdir / f"{kind}.net.xml"
    cmd = [
        str(sumo_binary("netconvert")),
        "-n", str(_write(workdir / "net.nod.xml", nodes)),
        "-e", str(_write(workdir / "net.edg.xml", edges)),
        "-x", str(_write(workdir / "net.con.xml", cons)),
        "-o", str(net),
        "--offset.disable-normalization", "true",
        "--no-turnarounds", "true",
        "--no-internal-links", "false",
        "--output.street-names", "false",
    ]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return net


def read_lanes(net: Path) -> pd.DataFrame:
    """Lane table of a .net.xml: lane id, edge, index, lateral centre y (first point), width."""
    rows = []
    for edge in ET.parse(net).getroot().iter("edge"):
        for lane in edge.iter("lane"):
            first = lane.attrib["shape"].split()[0].split(",")
            rows.append((lane.attrib["id"], edge.attrib["id"], int(lane.attrib["index"]), float(first[1]),
                         float(lane.attrib.get("width", "3.2"))))  # fmt: skip
    return pd.DataFrame(rows, columns=["lane", "edge", "index", "y", "width"])


def read_via_lanes(net: Path) -> dict[str, tuple[str, str]]:
    """Internal (junction) lane id -> (from edge, to edge) of its connection."""
    out: dict[str, tuple[str, str]] = {}
    for con in ET.parse(net).getroot().iter("connection"):
        via = con.attrib.get("via")
        if via is not None:
            out[via] = (con.attrib["from"], con.attrib["to"])
    return out


def run_sumo(
    net: Path, routes: Path, shapes: Path, preset: Preset, seed: int, fcd: Path, quiet: bool
) -> float:
    """Run SUMO once with FCD output restricted to the observed polygon; return wall seconds."""
    end = preset.warmup_s + preset.duration_s
    cmd = [
        str(sumo_binary()),
        "-n", str(net), "-r", str(routes), "-a", str(shapes),
        "--seed", str(seed),
        "--step-length", f"{preset.step_length}",
        "--lateral-resolution", "0.8",
        "--begin", "0", "--end", f"{end:.2f}",
        "--fcd-output", str(fcd),
        "--fcd-output.filter-shapes", "observed",
        "--fcd-output.attributes", "id,x,y,angle,type,speed,lane,acceleration",
        "--device.fcd.begin", f"{preset.warmup_s:.2f}",
        "--precision", "3",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
        "--collision.action", "warn",
        "--time-to-teleport", "300",
    ]  # fmt: skip
    if quiet:
        cmd += ["--no-step-log", "true"]
    else:
        cmd += ["--step-log.period", str(round(10 / preset.step_length))]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL if quiet else None)
    return time.perf_counter() - start


def read_fcd_rows(path: Path, types: tuple[VehicleType, ...]) -> pd.DataFrame:
    """FCD CSV -> one row per (vehicle, time): sid (SUMO id), time (s), front x/y, heading (rad,
    0 = +x), speed, accel, lane, vclass, length, width; in file order."""
    raw = pd.read_csv(path, sep=";", dtype={"vehicle_id": str, "vehicle_type": str, "vehicle_lane": str})
    raw = raw.dropna(subset=["vehicle_id"])
    tinfo = pd.DataFrame(
        {"vclass": [t.vclass for t in types], "length": [t.length for t in types],
         "width": [t.width for t in types]},
        index=[t.name for t in types],
    )  # fmt: skip
    vtype = raw["vehicle_type"].to_numpy()
    return pd.DataFrame(
        {
            "sid": raw["vehicle_id"].to_numpy(),
            "time": raw["timestep_time"].to_numpy(float),
            "x": raw["vehicle_x"].to_numpy(float),
            "y": raw["vehicle_y"].to_numpy(float),
            "heading": np.deg2rad(90.0 - raw["vehicle_angle"].to_numpy(float)),
            "speed": raw["vehicle_speed"].to_numpy(float),
            "accel": raw["vehicle_acceleration"].to_numpy(float),
            "lane": raw["vehicle_lane"].to_numpy(),
            "vclass": tinfo.loc[vtype, "vclass"].to_numpy(np.int64),
            "length": tinfo.loc[vtype, "length"].to_numpy(float),
            "width": tinfo.loc[vtype, "width"].to_numpy(float),
        }
    )


FCD_COLUMNS: tuple[str, ...] = (
    "vid", "step", "x", "y", "heading", "speed", "accel", "lane", "vclass", "length", "width",
)  # fmt: skip
"""The FCD table the writers take (sim/writers.py)."""


def read_fcd(path: Path, types: tuple[VehicleType, ...], step_length: float, begin_s: float) -> pd.DataFrame:
    """FCD CSV -> one row per (vehicle, step): vid (1.. by first appearance), step (0..), front x/y,
    heading (rad, 0 = +x), speed, accel, lane, vclass, length, width; sorted by (vid, step)."""
    rows = read_fcd_rows(path, types)
    rows["step"] = np.rint((rows["time"].to_numpy() - begin_s) / step_length).astype(np.int64)
    first = rows.groupby("sid", sort=True)["step"].min()
    order = first.reset_index().sort_values(["step", "sid"], kind="stable")
    vid_of = pd.Series(np.arange(1, len(order) + 1, dtype=np.int64), index=order["sid"].to_numpy())
    rows["vid"] = vid_of.loc[rows["sid"].to_numpy()].to_numpy()
    out = rows[list(FCD_COLUMNS)]
    return out.sort_values(["vid", "step"], kind="stable").reset_index(drop=True)


def _polygon_xml(x0: float, x1: float, y0: float, y1: float) -> str:
    shape = f"{x0},{y0} {x1},{y0} {x1},{y1} {x0},{y1}"
    return f'<additional>\n  <poly id="observed" shape="{shape}" fill="1" color="1,0,0"/>\n</additional>\n'


def simulate(preset: Preset, out_dir: Path, seed: int | None = None, quiet: bool = False) -> list[Path]:
    """Simulate `preset` (with its own seed unless `seed` is given) and write its raw files into
    `out_dir`; return the written paths."""
    seed = preset.seed if seed is None else seed
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"epn-sim-{preset.name}-") as tmp:
        work = Path(tmp)
        net = build_network(preset.kind, work, preset.bottleneck_lanes, preset.highd_bottleneck)
        if preset.kind == "highd":
            types = HIGHD_TYPES
            routes = HIGHD_BOTTLENECK_ROUTES if preset.highd_bottleneck else HIGHD_ROUTES
            poly = _polygon_xml(HIGHD_OBS_M[0] - 30, HIGHD_OBS_M[1] + 30, -40, 40)
        else:
            types, routes = NGSIM_TYPES, NGSIM_ROUTES
            poly = _polygon_xml(NGSIM_OBS_M[0] - 30, NGSIM_OBS_M[1] + 30, -100, 20)
        rou = _write(work / "routes.rou.xml", _routes_xml(types, routes, preset, seed))
        shapes = _write(work / "observed.add.xml", poly)
        fcd_path = work / "fcd.csv"
        wall = run_sumo(net, rou, shapes, preset, seed, fcd_path, quiet)
        fcd = read_fcd(fcd_path, types, preset.step_length, preset.warmup_s)
        lanes = read_lanes(net)
        if preset.kind == "highd":
            geometry = writers.HighDGeometry.from_lanes(lanes, HIGHD_OBS_M)
            paths = writers.write_highd(fcd, geometry, out_dir, frame_rate=1 / preset.step_length)
        else:
            geometry_n = writers.NgsimGeometry.from_net(lanes, read_via_lanes(net), NGSIM_OBS_M)
            rng = np.random.default_rng(seed)
            name = (
                "trajectories-sim.txt.gz" if preset.name == "ngsim" else f"trajectories-{preset.name}.txt.gz"
            )
            paths = [writers.write_ngsim(fcd, geometry_n, out_dir / name, preset.step_length, rng)]
    if not quiet:
        print(
            f"[{preset.name}] SUMO {wall:.1f} s, {fcd['vid'].nunique()} vehicles -> {[str(p) for p in paths]}"
        )
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="all", choices=[*PRESETS, "all"])
    parser.add_argument("--out", type=Path, default=SAMPLE_DATA_DIR, help="root; files go to OUT/<preset>/")
    parser.add_argument("--seed", type=int, default=None, help="SUMO seed (default: the preset's)")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="recorded seconds (default: preset's); a longer run repeats its traffic profile",
    )
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    names = list(COMMITTED_PRESETS) if args.preset == "all" else [args.preset]
    for name in names:
        preset = PRESETS[name]
        if args.duration is not None:
            preset = replace(preset, duration_s=args.duration)
        simulate(preset, args.out / preset.out_subdir, seed=args.seed, quiet=args.quiet)


if __name__ == "__main__":
    main()

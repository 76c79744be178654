"""Counterfactual scenes from SUMO: the same traffic, once untouched and once per intervention.

    python -m epn_lightning.sim.counterfactual --preset highd-interaction --out DIR
    python -m epn_lightning.sim.counterfactual --preset ngsim-interaction \
        --interventions brake,hard_brake,accelerate,left,right --out DIR

One main run of the preset's road and traffic (TraCI) saves the simulation state every
`--every` seconds. At each saved time t one ego per carriageway is chosen: a car in the first
part of the view with a same-lane leader and follower close by. From each saved state SUMO is
started again (`--load-state`, RNG included) and run for the future horizon: once untouched (the
factual world F) and once per intervention, with the egos commanded (`traci.vehicle.setSpeed`
every step for braking and accelerating, `changeLane` for a lane change) and every other
vehicle reacting as SUMO's car-following and lane-change models make it. Under braking and
accelerating the ego keeps its lane and wishes no lane change (`NO_LANE_CHANGE_WISH`): SUMO's
neighbours would otherwise make room for a strategic change that the ego is forbidden to make and
that no blinker shows (`--keep-ego-wishes` writes roots as they were before this). The two carriageways
do not interact, so both egos of a time are intervened on in the same run.

Each world is written in the preset's raw format (sim/writers.py) as one recording in which the
scenes follow one another in time: scene s's rows are the main run's history before t and the
world's own future after t, for the vehicles in view near the ego at t; vehicle ids are fixed
per scene, so they are the same in every world. manifest.csv (data/counterfactual.py) names
each scene's recording, frame of t, ego id and intervention; replay.json gives the noise floor,
the distance between two untouched replays of the same saved states. Interventions the road does
not allow (no lane to the left) or that SUMO did not carry out (a refused or aborted lane
change) are left out of the manifest, and that scene keeps its factual future in the world.
So that histories are the same in every world up to and including t, no speed or acceleration
reads a later row (highD: backward differences of the velocity; NGSIM: SUMO's own speed and
acceleration) and NGSIM-format worlds carry no measurement noise. Every world is read back with
the project's reader before the root is written.
The same seed gives the same scenes, egos and histories; after t SUMO does not replay a loaded
state bit for bit, and the worlds of two runs agree to within replay.json's noise floor.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import io
import json
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning import units
from epn_lightning.atomic import atomic_write_text
from epn_lightning.data.counterfactual import FACTUAL_WORLD, INTERVENTIONS, MANIFEST, MANIFEST_COLUMNS
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.highd import read_highd
from epn_lightning.data.ngsim import read_ngsim
from epn_lightning.sim import simulate as sim
from epn_lightning.sim import writers

HISTORY_S = 4.2
"""Seconds of the main run kept before each scene's t (samples need 2.8 s, the labels 4 s)."""
FUTURE_S = 5.4
"""Seconds simulated after t in every world (the samples need 5 s)."""
SCENE_GAP_S = 0.8
"""Empty time between two scenes of a recording, so no vehicle of one sees the other."""
EGO_WINDOW_M = (110.0, 230.0)
"""Where the ego's front may be at t, metres into the view along travel: its neighbours then
have a history in view behind it and a future in view ahead of it."""
KEEP_BEHIND_M, KEEP_AHEAD_M = 80.0, 80.0
"""Vehicles kept in a scene: in view at t, this far behind / ahead of the ego along travel (the
targets lie within 30.5 m of the ego, their neighbour grids within 30.5 m of them)."""
PARTNER_GAP_M = 30.0
"""An ego needs a same-lane leader and follower within this gap, so that both are its targets
(the target area A_tar reaches 100 ft = 30.5 m ahead and behind)."""
LANE_CHANGE_S = 3.0
"""Duration asked of a commanded lane change (changeLane)."""
DEFAULT_SEED = 7
"""SUMO seed of the counterfactual scenes by default: not the bundled recordings' 42, so a model
trained on the bundled sample of the same road is asked about traffic it has never seen."""
LANE_CHANGE_DONE_M = 2.0
"""A commanded lane change counts as carried out when the ego ends this far to that side."""
NO_LANE_CHANGE_WISH: dict[str, str] = {"lcStrategic": "-1", "lcSpeedGain": "0", "lcKeepRight": "0"}
"""The ego's lane-change model parameters (SL2015, `laneChangeModel.*`) under a longitudinal
intervention: no strategic, speed-gain or keep-right wish. `setLaneChangeMode(ego, 0)` only stops
the ego from carrying a wish out; a strategic wish still asks the follower in the lane it wants to
slow down for it, so that follower would stop behind an ego a lane away that never comes
(docs/results.md, "A braked ego's unseen wish")."""


class NoSceneError(RuntimeError):
    """The simulation offered no scene to intervene on (nothing is written)."""


class UnreadableWorldError(RuntimeError):
    """A written world does not read back through the project's reader (nothing is kept)."""


@dataclass(frozen=True)
class Intervention:
    """What the ego is made to do after t: accelerate at `accel_mps2` (speed held in [0, max]),
    or change `lane_offset` lanes (+1 left, -1 right)."""

    kind: str
    accel_mps2: float = 0.0
    lane_offset: int = 0


INTERVENTION_SETTINGS: dict[str, Intervention] = {
    "brake": Intervention("brake", accel_mps2=-3.0),
    "hard_brake": Intervention("hard_brake", accel_mps2=-6.0),
    "accelerate": Intervention("accelerate", accel_mps2=1.5),
    "left": Intervention("left", lane_offset=1),
    "right": Intervention("right", lane_offset=-1),
}
assert tuple(INTERVENTION_SETTINGS) == INTERVENTIONS


@dataclass(frozen=True)
class Road:
    """Where a preset's view is and which edges an ego may be on, per carriageway."""

    carriageways: tuple[str, ...]  # prefixes of the lane ids of each carriageway
    ego_edges: tuple[str, ...]  # edges in the view without ramps
    view: tuple[float, float]  # SUMO x-range in view
    travel_sign: dict[str, float]  # +1: travel towards +x


def road_of(preset: sim.Preset) -> Road:
    if preset.kind == "highd":
        return Road(("east", "west"), ("east", "west"), sim.HIGHD_OBS_M, {"east": 1.0, "west": -1.0})
    return Road(("main",), ("main_in", "aux", "main_out"), sim.NGSIM_OBS_M, {"main": 1.0})


def carriageway_of(road: Road, lane: str) -> str:
    """The carriageway of a SUMO lane id (highD: 'east'/'west' prefix; NGSIM: one)."""
    for name in road.carriageways:
        if lane.startswith(name) or len(road.carriageways) == 1:
            return name
    return road.carriageways[0]


def along_travel(road: Road, carriageway: str, x: float | np.ndarray) -> float | np.ndarray:
    """Metres into the view along travel of SUMO x."""
    sign = road.travel_sign[carriageway]
    return (x - road.view[0]) if sign > 0 else (road.view[1] - x)


# ---------------------------------------------------------------------------------------------
# SUMO runs
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SumoSetup:
    """The files and options every run of one preset shares."""

    preset: sim.Preset
    seed: int
    net: Path
    routes: Path
    shapes: Path
    types: tuple[sim.VehicleType, ...]

    def command(self, begin: float, end: float, fcd: Path, extra: list[str]) -> list[str]:
        return [
            str(sim.sumo_binary()),
            "-n", str(self.net), "-r", str(self.routes), "-a", str(self.shapes),
            "--seed", str(self.seed),
            "--step-length", f"{self.preset.step_length}",
            "--lateral-resolution", "0.8",
            "--begin", f"{begin:.2f}", "--end", f"{end:.2f}",
            "--fcd-output", str(fcd),
            "--fcd-output.filter-shapes", "observed",
            "--fcd-output.attributes", "id,x,y,angle,type,speed,lane,acceleration",
            "--precision", "3",
            "--save-state.rng", "true",
            "--save-state.precision", "8",
            "--no-warnings", "true",
            "--no-step-log", "true",
            "--duration-log.disable", "true",
            "--collision.action", "warn",
            "--time-to-teleport", "300",
            *extra,
        ]  # fmt: skip


def prepare_setup(preset: sim.Preset, seed: int, work: Path) -> SumoSetup:
    """Network, routes and the observed polygon of `preset`, as `sim.simulate` writes them."""
    net = sim.build_network(preset.kind, work, preset.bottleneck_lanes, preset.highd_bottleneck)
    if preset.kind == "highd":
        types = sim.HIGHD_TYPES
        routes = sim.HIGHD_BOTTLENECK_ROUTES if preset.highd_bottleneck else sim.HIGHD_ROUTES
        poly = sim._polygon_xml(sim.HIGHD_OBS_M[0] - 30, sim.HIGHD_OBS_M[1] + 30, -40, 40)
    else:
        types, routes = sim.NGSIM_TYPES, sim.NGSIM_ROUTES
        poly = sim._polygon_xml(sim.NGSIM_OBS_M[0] - 30, sim.NGSIM_OBS_M[1] + 30, -100, 20)
    rou = sim._write(work / "routes.rou.xml", sim._routes_xml(types, routes, preset, seed))
    shapes = sim._write(work / "observed.add.xml", poly)
    return SumoSetup(preset, seed, net, rou, shapes, types)


PORT_LOCK = Path(tempfile.gettempdir()) / "epn-lightning-traci-port.lock"
"""Held from choosing a free port until TraCI is connected to the SUMO started on it, so that two
runs on one machine (two generators side by side) cannot pick the same port and connect to each
other's simulation."""


class CrossedConnectionError(RuntimeError):
    """TraCI reached a SUMO other than the one this run started (a port taken by another run)."""


@contextlib.contextmanager
def port_claim() -> Iterator[None]:
    """An exclusive lock on PORT_LOCK across processes and threads (its own open file)."""
    with PORT_LOCK.open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


class TraciRun:
    """One SUMO process under TraCI, on its own port: the port is chosen and connected to under
    `port_claim`, and the connection is checked to reach this run's simulation (its net file)."""

    def __init__(self, command: list[str]) -> None:
        import sumolib
        import traci

        with port_claim():
            port = sumolib.miscutils.getFreeSocketPort()
            self.process = subprocess.Popen(
                [*command, "--remote-port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
            )
            self.label = f"epn-cf-{port}-{self.process.pid}"
            with contextlib.redirect_stdout(io.StringIO()):  # TraCI prints every refused attempt
                traci.connect(
                    port, numRetries=200, waitBetweenRetries=0.05, proc=self.process, label=self.label
                )
        self.traci = traci.getConnection(self.label)
        net = command[command.index("-n") + 1] if "-n" in command else None
        reached = self.traci.simulation.getOption("net-file")
        if net is not None and Path(reached).resolve() != Path(net).resolve():
            self.process.kill()
            raise CrossedConnectionError(
                f"TraCI on port {port} reached a SUMO of {reached}, not this run's {net}: another "
                "program took the port; run again"
            )

    def close(self) -> None:
        self.traci.close()
        self.process.wait(timeout=60)


@dataclass(frozen=True)
class Scene:
    """One ego at one saved time."""

    time: float
    state: Path
    ego: str  # SUMO id
    carriageway: str
    kept: tuple[str, ...]  # SUMO ids of the vehicles written for this scene
    lanes_left: int  # lanes to the ego's left at t
    lanes_right: int


def close_partner(partner: tuple[str, float] | None) -> bool:
    """A TraCI (id, gap) leader or follower that exists and is within PARTNER_GAP_M."""
    return bool(partner) and bool(partner[0]) and 0.0 <= partner[1] <= PARTNER_GAP_M


def choose_egos(conn, road: Road, time: float, state: Path) -> list[Scene]:  # noqa: ANN001
    """At most one ego per carriageway (the candidate nearest the middle of EGO_WINDOW_M)."""
    ids = list(conn.vehicle.getIDList())
    position = {v: conn.vehicle.getPosition(v) for v in ids}
    lane = {v: conn.vehicle.getLaneID(v) for v in ids}
    scenes = []
    for carriageway in road.carriageways:
        best: tuple[float, str] | None = None
        for v in ids:
            edge = conn.vehicle.getRoadID(v)
            if v.startswith("brake_") or edge not in road.ego_edges:
                continue
            if carriageway_of(road, lane[v]) != carriageway or conn.vehicle.getVehicleClass(v) != "passenger":
                continue
            s = along_travel(road, carriageway, position[v][0])
            if not EGO_WINDOW_M[0] <= s <= EGO_WINDOW_M[1]:
                continue
            leader = conn.vehicle.getLeader(v, PARTNER_GAP_M)
            follower = conn.vehicle.getFollower(v, PARTNER_GAP_M)  # may name one further back
            if not close_partner(leader) or not close_partner(follower):
                continue
            score = abs(s - 0.5 * sum(EGO_WINDOW_M))
            if best is None or score < best[0]:
                best = (score, v)
        if best is None:
            continue
        ego = best[1]
        s_ego = along_travel(road, carriageway, position[ego][0])
        kept = tuple(
            v
            for v in ids
            if carriageway_of(road, lane[v]) == carriageway
            and -KEEP_BEHIND_M <= along_travel(road, carriageway, position[v][0]) - s_ego <= KEEP_AHEAD_M
        )
        index = conn.vehicle.getLaneIndex(ego)
        lanes = conn.edge.getLaneNumber(conn.vehicle.getRoadID(ego))
        scenes.append(Scene(time, state, ego, carriageway, kept, lanes - 1 - index, index))
    return scenes


def main_run(setup: SumoSetup, road: Road, times: list[float], work: Path, fcd: Path) -> list[Scene]:
    """Run the preset from 0 to the last scene's end, saving the state at each of `times`."""
    end = times[-1] + FUTURE_S
    begin_fcd = max(0.0, times[0] - HISTORY_S)
    command = setup.command(0.0, end, fcd, ["--device.fcd.begin", f"{begin_fcd:.2f}"])
    run = TraciRun(command)
    scenes: list[Scene] = []
    try:
        conn = run.traci
        for time in times:
            while conn.simulation.getTime() < time - 1e-9:
                conn.simulationStep()
            state = work / f"state_{time:.2f}.xml"
            conn.simulation.saveState(str(state))
            scenes += choose_egos(conn, road, time, state)
        conn.simulationStep()  # SUMO writes a step's FCD rows when the next step starts
    finally:
        run.close()
    return scenes


def lane_change_possible(scene: Scene, intervention: Intervention) -> bool:
    if intervention.lane_offset > 0:
        return scene.lanes_left >= intervention.lane_offset
    if intervention.lane_offset < 0:
        return scene.lanes_right >= -intervention.lane_offset
    return True


def branch_run(
    setup: SumoSetup,
    road: Road,
    time: float,
    state: Path,
    egos: list[Scene],
    intervention: Intervention | None,
    fcd: Path,
    keep_ego_wishes: bool = False,
) -> dict[str, bool]:
    """Run from the saved state at `time` for FUTURE_S, the egos under `intervention` (None: the
    untouched world); returns per ego whether the intervention was carried out. Under a
    longitudinal intervention the egos wish no lane change (`NO_LANE_CHANGE_WISH`) unless
    `keep_ego_wishes`."""
    command = setup.command(
        time, time + FUTURE_S, fcd, ["--load-state", str(state), "--device.fcd.begin", f"{time:.2f}"]
    )
    run = TraciRun(command)
    done = {scene.ego: intervention is None for scene in egos}
    try:
        conn = run.traci
        dt = setup.preset.step_length
        start_speed = {s.ego: conn.vehicle.getSpeed(s.ego) for s in egos}
        start_lane = {s.ego: conn.vehicle.getLaneIndex(s.ego) for s in egos}
        start_y = {s.ego: conn.vehicle.getPosition(s.ego)[1] for s in egos}
        max_speed = {s.ego: conn.vehicle.getMaxSpeed(s.ego) for s in egos}
        if intervention is not None:
            for scene in egos:
                conn.vehicle.setLaneChangeMode(scene.ego, 0 if intervention.lane_offset == 0 else 1621)
                if intervention.lane_offset == 0 and not keep_ego_wishes:
                    for name, value in NO_LANE_CHANGE_WISH.items():
                        conn.vehicle.setParameter(scene.ego, f"laneChangeModel.{name}", value)
                if intervention.lane_offset:
                    target = start_lane[scene.ego] + intervention.lane_offset
                    conn.vehicle.changeLane(scene.ego, target, LANE_CHANGE_S)
        step = 0
        while conn.simulation.getTime() < time + FUTURE_S - 1e-9:
            step += 1
            if intervention is not None and intervention.accel_mps2:
                for scene in egos:
                    if scene.ego in conn.vehicle.getIDList():
                        speed = start_speed[scene.ego] + intervention.accel_mps2 * dt * step
                        conn.vehicle.setSpeed(scene.ego, float(np.clip(speed, 0.0, max_speed[scene.ego])))
            conn.simulationStep()
        if intervention is not None:
            present = set(conn.vehicle.getIDList())
            for scene in egos:
                if intervention.lane_offset == 0:
                    done[scene.ego] = True
                elif scene.ego in present:
                    sign = road.travel_sign[scene.carriageway]
                    moved_left = sign * (conn.vehicle.getPosition(scene.ego)[1] - start_y[scene.ego])
                    done[scene.ego] = moved_left * intervention.lane_offset > LANE_CHANGE_DONE_M
    finally:
        run.close()
    return done


# ---------------------------------------------------------------------------------------------
# Worlds -> raw files
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneLayout:
    """Where scene s lies in a world's recording: steps [s * stride, s * stride + span); t at
    step s * stride + t_step (the frame of t is that step + 1, on the 5 Hz grid)."""

    step_length: float
    history_steps: int
    future_steps: int
    stride: int

    @classmethod
    def of(cls, step_length: float) -> SceneLayout:
        per_sample = round(0.2 / step_length)  # raw steps per 5 Hz sample
        history = int(np.ceil(HISTORY_S / step_length / per_sample)) * per_sample
        future = round(FUTURE_S / step_length)
        gap = int(np.ceil(SCENE_GAP_S / step_length / per_sample)) * per_sample
        stride = int(np.ceil((history + future) / per_sample)) * per_sample + gap
        return cls(step_length, history, future, stride)

    def t_step(self, scene: int) -> int:
        """The step of t: one before a multiple of the 5 Hz grid, as frame = step + 1."""
        return scene * self.stride + self.history_steps - 1

    def frame(self, scene: int) -> int:
        return self.t_step(scene) + 1


def scene_rows(
    rows: pd.DataFrame, scene: Scene, index: int, layout: SceneLayout, after: bool
) -> pd.DataFrame:
    """The FCD rows (sim.read_fcd_rows) of the scene's kept vehicles, before and at t (`after`
    False, from the main run) or after t (True, from a world's run), with the scene's vehicle
    ids (index * 1000 + 1 .. in kept order) and steps."""
    offset = np.rint((rows["time"].to_numpy() - scene.time) / layout.step_length).astype(np.int64)
    if after:
        window = (offset > 0) & (offset <= layout.future_steps)
    else:
        window = (offset <= 0) & (offset > -layout.history_steps)
    ids = pd.Series(np.arange(1, len(scene.kept) + 1) + 1000 * (index + 1), index=list(scene.kept))
    keep = window & rows["sid"].isin(ids.index).to_numpy()
    chosen = rows[keep].copy()
    chosen["vid"] = ids.loc[chosen["sid"].to_numpy()].to_numpy()
    chosen["step"] = layout.t_step(index) + offset[keep]
    return chosen


def world_table(
    history: pd.DataFrame, futures: list[pd.DataFrame], scenes: list[Scene], layout: SceneLayout
) -> pd.DataFrame:
    """The FCD table of one world: every scene's history and its future (futures[i]: the FCD rows
    of the run that scene i's future is taken from)."""
    parts = []
    for index, (scene, future) in enumerate(zip(scenes, futures, strict=True)):
        parts.append(scene_rows(history, scene, index, layout, after=False))
        parts.append(scene_rows(future, scene, index, layout, after=True))
    table = pd.concat(parts, ignore_index=True)[list(sim.FCD_COLUMNS)]
    return table.sort_values(["vid", "step"], kind="stable").reset_index(drop=True)


def carried_key(time: float, ego: str) -> str:
    """The key of one ego at one saved time in `generate`'s record of carried-out interventions."""
    return f"{time}:{ego}"


def scene_futures(
    futures: dict[str, dict[float, pd.DataFrame]],
    carried: dict[str, dict[str, bool]],
    world: str,
    scenes: list[Scene],
) -> list[pd.DataFrame]:
    """The run each scene's future is taken from in `world`: the world's own run where its
    intervention was carried out for the scene's ego, the factual run otherwise (a lane change
    the road does not allow, or one SUMO refused or aborted half-way, which can jump sideways
    in one step), so no world holds a manoeuvre the manifest does not name."""
    chosen = []
    for scene in scenes:
        own = world == FACTUAL_WORLD or carried[world][carried_key(scene.time, scene.ego)]
        chosen.append(futures[world if own else FACTUAL_WORLD][scene.time])
    return chosen


def write_world(
    table: pd.DataFrame, preset: sim.Preset, net: Path, out_dir: Path, recording: str
) -> list[Path]:
    """One world's raw files (the preset's format), vehicle ids as given."""
    out_dir.mkdir(parents=True, exist_ok=True)
    lanes = sim.read_lanes(net)
    if preset.kind == "highd":
        geometry = writers.HighDGeometry.from_lanes(lanes, sim.HIGHD_OBS_M)
        rate = 1 / preset.step_length
        return writers.write_highd(table, geometry, out_dir, rate, recording, renumber=False, backward=True)
    geometry_n = writers.NgsimGeometry.from_net(lanes, sim.read_via_lanes(net), sim.NGSIM_OBS_M)
    path = out_dir / f"{recording}.txt.gz"
    rng = np.random.default_rng(0)
    return [writers.write_ngsim(table, geometry_n, path, preset.step_length, rng, False, 0.0, backward=True)]


def recording_name(preset: sim.Preset) -> str:
    """The file prefix of each world's recording and the name the reader gives it."""
    return "01" if preset.kind == "highd" else "trajectories-counterfactual"


def replay_noise(first: pd.DataFrame, second: pd.DataFrame, horizon_s: float) -> dict[str, float]:
    """Max and 99th percentile (m) of the position difference of the same vehicle at the same
    time in two untouched replays, up to `horizon_s` after the start."""
    key = ["sid", "time"]
    joined = first.merge(second, on=key, suffixes=("_a", "_b"))
    start = min(first["time"].min(), second["time"].min())
    joined = joined[joined["time"] <= start + horizon_s + 1e-6]
    distance = np.hypot(joined["x_a"] - joined["x_b"], joined["y_a"] - joined["y_b"]).to_numpy()
    if distance.size == 0:
        return {"max_m": float("nan"), "p99_m": float("nan"), "rows": 0}
    return {
        "max_m": float(distance.max()),
        "p99_m": float(np.quantile(distance, 0.99)),
        "rows": int(distance.size),
    }


def scene_times(preset: sim.Preset, every_s: float) -> list[float]:
    """Saved times: from the start of recording plus the history, every `every_s`, to the end."""
    first = preset.warmup_s + HISTORY_S
    last = preset.warmup_s + preset.duration_s - FUTURE_S
    return [round(t, 2) for t in np.arange(first, last + 1e-9, every_s)]


def generate(
    preset: sim.Preset,
    out_dir: Path,
    interventions: list[str],
    every_s: float = 6.0,
    seed: int | None = None,
    replays: int = 3,
    progress: bool = True,
    keep_ego_wishes: bool = False,
) -> pd.DataFrame:
    """Write the counterfactual root of `preset` into `out_dir`; returns the manifest.
    `keep_ego_wishes` leaves a braking or accelerating ego its lane-change wishes (`branch_run`)."""
    seed = DEFAULT_SEED if seed is None else seed
    road = road_of(preset)
    layout = SceneLayout.of(preset.step_length)
    recording = recording_name(preset)
    staging = out_dir.with_name(out_dir.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    with tempfile.TemporaryDirectory(prefix=f"epn-cf-{preset.name}-") as tmp:
        work = Path(tmp)
        setup = prepare_setup(preset, seed, work)
        main_fcd = work / "main.csv"
        times = scene_times(preset, every_s)
        scenes = main_run(setup, road, times, work, main_fcd) if times else []
        if not scenes:
            raise NoSceneError(
                f"no ego at the {len(times)} saved times of {preset.name} has a same-lane leader and "
                f"follower within {PARTNER_GAP_M:g} m: simulate longer (--duration) or more often (--every)"
            )
        history = sim.read_fcd_rows(main_fcd, setup.types)
        by_time: dict[float, list[Scene]] = {}
        for scene in scenes:
            by_time.setdefault(scene.time, []).append(scene)
        worlds = [None, *(INTERVENTION_SETTINGS[kind] for kind in interventions)]
        futures: dict[str, dict[float, pd.DataFrame]] = {}
        carried: dict[str, dict[str, bool]] = {}
        noise: list[dict[str, float]] = []
        for number, (time, egos) in enumerate(sorted(by_time.items())):
            state = egos[0].state
            for intervention in worlds:
                name = FACTUAL_WORLD if intervention is None else intervention.kind
                applicable = [
                    s for s in egos if intervention is None or lane_change_possible(s, intervention)
                ]
                fcd = work / f"{name}_{time:.2f}.csv"
                done = branch_run(setup, road, time, state, applicable, intervention, fcd, keep_ego_wishes)
                futures.setdefault(name, {})[time] = sim.read_fcd_rows(fcd, setup.types)
                for scene in egos:
                    carried.setdefault(name, {})[carried_key(time, scene.ego)] = done.get(scene.ego, False)
            if number < replays:
                again = work / f"F_again_{time:.2f}.csv"
                branch_run(setup, road, time, state, egos, None, again)
                noise.append(
                    replay_noise(futures[FACTUAL_WORLD][time], sim.read_fcd_rows(again, setup.types), 5.0)
                )
            if progress:
                print(f"[counterfactual {preset.name}] t = {time:.1f} s: {len(egos)} egos, "
                      f"{number + 1}/{len(by_time)} times", flush=True)  # fmt: skip
        ordered = [s for _, group in sorted(by_time.items()) for s in group]
        manifest_rows = []
        for name in futures:
            table = world_table(history, scene_futures(futures, carried, name, ordered), ordered, layout)
            write_world(table, preset, setup.net, staging / name, recording)
            if name == FACTUAL_WORLD:
                continue
            setting = INTERVENTION_SETTINGS[name]
            for index, scene in enumerate(ordered):
                if carried[name][carried_key(scene.time, scene.ego)]:
                    ego_id = 1000 * (index + 1) + scene.kept.index(scene.ego) + 1
                    frame = layout.frame(index)
                    row = (index, name, recording, frame, ego_id, setting.accel_mps2, setting.lane_offset)
                    manifest_rows.append(row)
    manifest = pd.DataFrame(manifest_rows, columns=list(MANIFEST_COLUMNS))
    atomic_write_text(staging / MANIFEST, manifest.to_csv(index=False, lineterminator="\n"))
    summary = {
        "preset": preset.name,
        "seed": seed,
        "scenes": len(ordered),
        "interventions": {kind: int((manifest["intervention"] == kind).sum()) for kind in interventions},
        "replay_noise_5s": noise,
        "ego_lane_change_wishes": "kept" if keep_ego_wishes else "none under brake, hard_brake, accelerate",
        "history_s": HISTORY_S,
        "future_s": FUTURE_S,
    }
    atomic_write_text(staging / "replay.json", json.dumps(summary, indent=2) + "\n")
    try:
        check_readable(staging, preset, list(futures))
    except UnreadableWorldError:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(out_dir, ignore_errors=True)
    staging.rename(out_dir)
    return manifest


def check_readable(root: Path, preset: sim.Preset, worlds: list[str]) -> None:
    """Read every world back with the reader that training and evaluation use; a value it
    refuses (a physical bound) raises UnreadableWorldError with the reader's message."""
    for world in worlds:
        try:
            if preset.kind == "highd":
                read_highd(root / world, sample_rate_hz=units.SAMPLE_RATE_HZ)
            else:
                read_ngsim(root / world)
        except DataFormatError as error:
            raise UnreadableWorldError(f"world {world} does not read back: {error}") from error


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--preset", default="highd-interaction", choices=["highd-interaction", "ngsim-interaction"]
    )
    parser.add_argument("--interventions", default=",".join(INTERVENTIONS), help="comma-separated kinds")
    parser.add_argument("--out", type=Path, required=True, help="the counterfactual root to write")
    parser.add_argument("--every", type=float, default=6.0, help="seconds between saved times")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="recorded seconds (default: preset's; longer repeats its demand)",
    )
    parser.add_argument("--seed", type=int, default=None, help=f"SUMO seed (default {DEFAULT_SEED})")
    parser.add_argument("--replays", type=int, default=3, help="saved times replayed twice (noise floor)")
    parser.add_argument(
        "--keep-ego-wishes",
        action="store_true",
        help="leave a braking or accelerating ego its lane-change wishes, as roots were written before",
    )
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    kinds = [k for k in args.interventions.split(",") if k]
    unknown = [k for k in kinds if k not in INTERVENTIONS]
    if unknown or not kinds:
        parser.error(
            f"--interventions: expected kinds of {', '.join(INTERVENTIONS)}, found {args.interventions!r}"
        )
    preset = sim.PRESETS[args.preset]
    if args.duration is not None:
        preset = replace(preset, duration_s=args.duration)
    try:
        manifest = generate(
            preset, args.out, kinds, args.every, args.seed, args.replays, not args.quiet, args.keep_ego_wishes
        )
    except (NoSceneError, UnreadableWorldError, CrossedConnectionError) as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    print(f"{args.out}: {manifest['scene'].nunique()} scenes, {len(manifest)} interventions")


if __name__ == "__main__":
    main()

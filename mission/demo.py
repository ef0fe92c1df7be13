"""``navstack demo``: the SITL, the offboard controller and a bundled policy, one command.

Runs the bundled scenario ``demo-copter`` (or ``demo-rover``): starts ``navstack sitl``
with the ground-station link on PX4's default port (UDP 14550, so QGroundControl and
MAVProxy can watch with their defaults), flies the bundled policy through the scenario's
goals over MAVLink, prints each goal and the totals, and writes into ``out``: the
``.tlog`` of every frame, the SITL's log, and ``trajectory.png``, the estimated path over
the world.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

from autopilot.modes import VehicleKind
from mission.bundled import bundled_scenarios
from mission.scenarios import ScenarioResult, load_scenario, run_scenario
from navstack import checks
from sitl.plot import draw_world
from sitl.world import load_world

GCS_PORT = 14550
DEMO_OUTPUTS = ("demo.tlog", "trajectory.png", "sitl-*.log", "params-*.json")
"""What a demo writes into its ``out``: the frames, the picture, the SITL's log and
parameters."""


def demo_scenario(vehicle: str) -> Path:
    """The bundled demo scenario file of a vehicle."""
    for path in bundled_scenarios():
        if path.stem == f"demo-{vehicle}":
            return path
    raise FileNotFoundError(f"no bundled demo scenario for {vehicle!r}")


@dataclass(frozen=True)
class DemoSettings:
    """One ``navstack demo``.

    Attributes:
        vehicle: whose demo scenario (``demo-<vehicle>``) is flown.
        out: the folder for the ``.tlog``, the SITL's log and the picture.
        speedup: sim seconds per wall second, positive; ``None``: the scenario's.
        force: write into an ``out`` that holds an earlier demo's files
            (:data:`DEMO_OUTPUTS`), which are refused otherwise.
    """

    vehicle: VehicleKind = VehicleKind.COPTER
    out: Path = Path("navstack-demo")
    speedup: float | None = None
    force: bool = False

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "vehicle", VehicleKind(self.vehicle))
        except ValueError:
            kinds = " or ".join(kind.value for kind in VehicleKind)
            raise checks.refuse("--vehicle", kinds, self.vehicle) from None
        if self.speedup is not None:
            checks.positive("--speedup", self.speedup)
        checks.output_dir("--out", self.out, DEMO_OUTPUTS, self.force)


def run_demo(settings: DemoSettings) -> int:
    """Fly the demo; 0 if the scenario passed."""
    scenario = load_scenario(demo_scenario(settings.vehicle.value))
    if settings.speedup is not None:
        scenario = dataclasses.replace(scenario, speedup=settings.speedup)
    out = settings.out
    out.mkdir(parents=True, exist_ok=True)
    tlog = out / "demo.tlog"
    result = run_scenario(scenario, out, gcs_port=GCS_PORT, tlog=tlog)
    picture = out / "trajectory.png"
    draw_flight(result, picture)
    print(result.line())
    print(f"written: {tlog}, {picture}, {out / 'sitl-0.log'}")
    return 0 if result.passed else 1


def draw_flight(result: ScenarioResult, path: Path) -> None:
    """The estimated path (north up, east right) with the start and each goal."""
    scenario = result.scenario
    fig = Figure(figsize=(6, 6.3), dpi=120)
    ax = fig.subplots()
    draw_world(ax, load_world(scenario.world))
    trail = result.report.trajectory_ned
    if trail:
        north = [p[0] for p in trail]
        east = [p[1] for p in trail]
        ax.plot(east, north, color="#1f77b4", lw=1.2, label="path (EKF estimate)")
        ax.scatter(east[0], north[0], marker="o", color="#1f77b4", s=30, zorder=3)
    for i, (goal, outcome) in enumerate(
        zip(scenario.goals, [g.outcome for g in result.report.goals], strict=False), start=1
    ):
        colour = "#2ca02c" if outcome == "reached" else "#d62728"
        ax.scatter(goal[1], goal[0], marker="*", s=120, color=colour, zorder=4)
        ax.annotate(str(i), (goal[1], goal[0]), textcoords="offset points", xytext=(6, 6))
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(result.line(), fontsize=7, wrap=True)
    fig.savefig(path)

"""The settings tree of the whole system: its components, and the one parser every command and service uses.

    --set <component>.<name>=<value>     (docs/design.md, "Settings"; `agpf settings` prints the tree)

`parse` validates every item against the tree (an unknown component or name, or a bad value, raises
ParameterError naming it: exit 2 at the command line). `Settings.for_service` gives each service the items it
reads, under the same names; a setting that no running part reads is refused by `Settings.require_read`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

from services.planner_global.node import GLOBAL
from services.planner_local.params import LOCAL, flown_params
from services.planner_local.perception import PERCEPTION
from shared.errors import ParameterError
from shared.fleet import FLEET
from shared.lidar import LIDAR
from shared.settings import Component, from_toml, items_of, split

SERVICES = ("planner_global", "planner_local", "sensor_sim", "vehicle_sim")
SIM = "agpf sim"  # the in-process simulator: it reads every component


@dataclass(frozen=True)
class SimParams:
    """The in-process simulator's own settings (`agpf sim`); `sim.seed` seeds the noise of every sensor."""

    setpoint_rate_hz: float = 50.0  # vehicle_sim's ticks at most this often (on the autopilot's 30 Hz position)
    time_limit_s: float = 0.0  # mission time; 0 = 3 x the global path at cruise speed + 30 s
    record_hz: float = 10.0  # trajectory samples per second in the result
    rejoin_tol_m: float = 0.3  # back on the global path within this distance
    seed: int = 0  # seeds the LiDAR's and the state's noise (off by default: --set noise=realistic)

    def validate(self) -> "SimParams":
        for name in ("setpoint_rate_hz", "record_hz", "rejoin_tol_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ParameterError(name, f"must be > 0, got {getattr(self, name)}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s >= 0):
            raise ParameterError("time_limit_s", f"must be >= 0, got {self.time_limit_s}")
        return self


SIM_COMPONENT = Component("sim", SIM, (SimParams,), "the in-process simulator (agpf sim) and the noise seed",
                          field_readers=(("seed", ("sensor_sim", "vehicle_sim")),))

def _state_kinds():
    from services.vehicle_sim.estimate import StateNoise
    return (StateNoise,)


def _quad_kinds():
    from services.vehicle_sim.quad import QuadParams
    return (QuadParams,)


# vehicle_sim's are imported when a tree names them: a planner process never loads the simulator's modules
STATE = Component("state", "vehicle_sim", _state_kinds, "the noise of the vehicle state the planners receive")
QUAD = Component("quad", "vehicle_sim", _quad_kinds, "the internal autopilot's quadrotor (PX4 parameter names)",
                 # the vertical speed limits bound planner_local's climb and sink rates (flown_params)
                 field_readers=tuple((f, ("planner_local",)) for f in ("MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN")))
COMPONENTS: dict[str, Component] = {c.name: c for c in (LOCAL, PERCEPTION, FLEET, GLOBAL, LIDAR, STATE, QUAD,
                                                          SIM_COMPONENT)}


class Settings:
    """A validated tree: {component: {name: value as given}}, with each component's parameters built."""

    def __init__(self, groups: dict[str, dict[str, str]]):
        self.groups = groups
        self._built = {name: COMPONENTS[name].build(values) for name, values in groups.items()}  # validated

    def _component(self, name: str) -> tuple:
        if name not in self._built:  # defaults: built when asked for
            self._built[name] = COMPONENTS[name].build({})
        return self._built[name]

    def get(self, component: str):
        """The component's parameters (a tuple when it has several dataclasses). The LiDAR's and the state's
        noise take sim.seed unless a seed of their own is given."""
        built = self._component(component)
        if component in ("lidar", "state") and "seed" not in self.groups.get(component, {}):
            built = (dataclasses.replace(built[0], seed=self._component("sim")[0].seed),)
        return built if len(built) > 1 else built[0]

    def local_params(self):
        """planner_local's coefficients as it flies them (R_L from lidar.range_m, the period from the rate)."""
        return flown_params(*self.get("local"), self.get("lidar"))

    def items(self, *components: str) -> list[str]:
        """The items given, as `component.name=value` (of these components only, if named)."""
        return items_of(self.groups, components or None)

    def read_by(self, reader: str) -> list[str]:
        """The items that `reader` (a service, or `agpf sim`) reads."""
        return [f"{c}.{n}={v}" for c, values in self.groups.items() for n, v in values.items()
                if reader == SIM or reader in COMPONENTS[c].readers_of(n)]

    def require_read(self, readers, where: str) -> None:
        """Refuse a setting that none of `readers` reads (it would do nothing, silently)."""
        for c, values in self.groups.items():
            for n in values:
                if not set(COMPONENTS[c].readers_of(n)) & set(readers):
                    raise ParameterError(f"{c}.{n}", f"is read by {' and '.join(COMPONENTS[c].readers_of(n))}, "
                                                     f"which {where} does not run")


def parse_tree(items: list[str] | None = None, file: str | None = None) -> Settings:
    """The tree of a settings file (TOML) and `--set` items (which win), validated."""
    given = []
    if file:
        try:
            with open(file, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            raise ParameterError("--settings", f"cannot read {file}: {e.strerror}") from None
        given += from_toml(text, file)
    given += list(items or [])
    try:
        groups = split(given)
    except ParameterError as e:
        if _having(e.field):
            raise ParameterError(e.field, f"a setting is <component>.<name>: {_having(e.field)}") from None
        raise
    for component, values in groups.items():
        if component not in COMPONENTS:
            name = next(iter(values))
            hint = _having(name) or f"components: {', '.join(COMPONENTS)}"
            raise ParameterError(f"{component}.{name}", f"unknown component {component!r}; {hint}")
        known = COMPONENTS[component].names()
        for name in values:
            if name not in known:
                hint = _having(name) or "`agpf settings` lists them"
                raise ParameterError(f"{component}.{name}", f"unknown setting; {hint}")
    return Settings(groups)


def _having(name: str) -> str:
    """'did you mean local.K_O or global.K_O?' for a name some components have ('' if none)."""
    owners = [c.name for c in COMPONENTS.values() if name in c.names()]
    return f"did you mean {' or '.join(f'{c}.{name}' for c in owners)}?" if owners else ""


SETTINGS_ENV = "AGPF_SET"  # a deployment's settings, space-separated, for every service (compose.yaml)


def route_margin_m(items: list[str]) -> float:
    """What planner_global adds to its inflation (`items`: the settings it reads): planner_local's margins grow with
    the speed it flies (envelope.speed_margin_m), and a route through a gap wider than global.inflate_m only left
    the local planner no way along it (movers seed 20 at 3 m/s: 45 s between AVOID_STATIC and RETURN)."""
    from services.planner_local.envelope import speed_margin_m

    return speed_margin_m(parse_tree(items).local_params())


def service_settings(name: str, args) -> Settings:
    """A service's settings: its `--set` items must all be read by it (one that is not would do nothing);
    AGPF_SET's (shared by every service of a deployment) and the settings file's are checked as a tree, and
    each service takes what it reads (`Settings.read_by`)."""
    parse_tree(args.set).require_read([name], f"services.{name}")
    return parse_tree(os.environ.get(SETTINGS_ENV, "").split() + list(args.set), args.settings)


def tree_rows() -> list[dict]:
    """Every setting of the tree (`agpf settings`)."""
    return [row for c in COMPONENTS.values() for row in c.rows()]

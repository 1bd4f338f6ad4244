"""One settings tree: every setting is `<component>.<name>=<value>` (docs/design.md, "Settings").

A component is one or more parameter dataclasses (their field names disjoint), the service that owns them and the
services that read them. The same names hold in `agpf sim`, `agpf up`, `agpf replay`, the benchmarks, a settings
file (TOML, one table per component) and the compose file (`AGPF_SET`). This module is the tree's machinery and
stays free of the services; `services.settings` lists the components.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from dataclasses import dataclass

from shared.errors import ParameterError
from shared.noise import expand_noise
from shared.planning.params import replace_from_strings

UNITS = (("_mps2", "m/s^2"), ("_mps", "m/s"), ("_per_s", "1/s"), ("_deg", "deg"), ("_hz", "Hz"), ("_ms", "ms"),
         ("_s", "s"), ("_m", "m"))


def unit_of(name: str) -> str:
    """The unit a field's name carries (STYLE: units in names); '' for a plain number."""
    return next((unit for suffix, unit in UNITS if name.endswith(suffix)), "")


@dataclass(frozen=True)
class Component:
    """One branch of the tree."""

    name: str
    owner: str  # the service (or command) that owns these parameters
    kinds_or_loader: object  # their dataclasses, or a function that imports them (another service's, on demand)
    doc: str
    readers: tuple[str, ...] = ()  # what else reads the whole component
    field_readers: tuple[tuple[str, tuple[str, ...]], ...] = ()  # (field, what else reads that field)
    hidden: frozenset[str] = frozenset()  # fields the system derives (not settable)

    @property
    def kinds(self) -> tuple[type, ...]:
        return self.kinds_or_loader() if callable(self.kinds_or_loader) else self.kinds_or_loader

    def names(self) -> list[str]:
        return [f.name for kind in self.kinds for f in dataclasses.fields(kind) if f.name not in self.hidden]

    def readers_of(self, name: str) -> tuple[str, ...]:
        return (self.owner, *self.readers, *dict(self.field_readers).get(name, ()))

    def build(self, values: dict[str, str]) -> tuple:
        """Each dataclass with the values that name its fields, validated; an error names `component.field`."""
        out = []
        for kind in self.kinds:
            mine = {k: v for k, v in values.items() if k in {f.name for f in dataclasses.fields(kind)}}
            try:
                out.append(replace_from_strings(kind(), mine, f"{self.name}."))
            except ParameterError as e:
                field = e.field if e.field.startswith(f"{self.name}.") else f"{self.name}.{e.field}"
                raise ParameterError(field, e.problem) from None
        return tuple(out)

    def rows(self) -> list[dict]:
        """Every settable field: name, default, unit, type and the comment beside it in its dataclass."""
        rows = []
        for kind in self.kinds:
            notes = _field_comments(kind)
            default = kind()
            for f in dataclasses.fields(kind):
                if f.name in self.hidden:
                    continue
                value = getattr(default, f.name)
                rows.append({"name": f"{self.name}.{f.name}", "default": value, "unit": unit_of(f.name),
                             "type": type(value).__name__, "owner": self.owner,
                             "read_by": list(self.readers_of(f.name)[1:]), "doc": notes.get(f.name, "")})
        return rows


def _field_comments(kind: type) -> dict[str, str]:
    """The `# ...` comment on each field's line of a dataclass's source (its one-line doc)."""
    try:
        source = inspect.getsource(kind)
    except (OSError, TypeError):
        return {}
    return {m.group(1): m.group(2).strip() for m in re.finditer(r"^\s+(\w+): [^#\n]*#\s*(.*)$", source, re.M)}


def split(items: list[str] | None) -> dict[str, dict[str, str]]:
    """`--set` items as {component: {name: value}}, the noise profile expanded (later items win); a name without
    a component, or an item without `=`, raises ParameterError naming it."""
    groups: dict[str, dict[str, str]] = {}
    for item in expand_noise(items):
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq:
            raise ParameterError("--set", f"expected <component>.<name>=<value>, got {item!r}")
        component, dot, field = name.partition(".")
        if not dot or not component or not field:
            raise ParameterError(name, "a setting is <component>.<name>=<value> (see `agpf settings`)")
        groups.setdefault(component, {})[field] = value.strip()
    return groups


def items_of(groups: dict[str, dict[str, str]], components=None) -> list[str]:
    """The tree (or some of its components) back as `component.name=value` items."""
    return [f"{c}.{n}={v}" for c, values in groups.items() if components is None or c in components
            for n, v in values.items()]


def group(items: list[str] | None, component: str) -> dict[str, str]:
    """One component's `{name: value}` of full-name items (other components are not looked at)."""
    prefix = component + "."
    out = {}
    for item in items or []:
        name, _, value = item.partition("=")
        if name.strip().startswith(prefix):
            out[name.strip()[len(prefix):]] = value.strip()
    return out


def from_toml(text: str, source: str = "settings file") -> list[str]:
    """A settings file: one TOML table per component (`[local]` / `K_O = 3`), or dotted keys; as items."""
    import tomllib

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(source, f"not TOML: {e}") from None
    items = []
    for component, table in doc.items():
        if component == "noise" and isinstance(table, str):
            items.append(f"noise={table}")
            continue
        if not isinstance(table, dict):
            raise ParameterError(f"{source}: {component}", "expected a table of <name> = <value> (a component)")
        for name, value in table.items():
            if isinstance(value, (dict, list)):
                raise ParameterError(f"{component}.{name}", "expected a single value")
            value = str(value).lower() if isinstance(value, bool) else value
            items.append(f"{component}.{name}={value}")
    return items

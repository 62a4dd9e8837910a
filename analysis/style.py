"""How a law looks in every figure and table of a report: its colour, its legend text, the
names of its gains, and the reference's style.  Pure (no matplotlib): the figure modules and
the tables take their styles from here, so a law has the same colour in every figure of a
report and the same words in every legend.

- :func:`law_color`: one colour per built-in law (Okabe–Ito, colour-blind safe); a plugin
  law gets one of the remaining colours, chosen from its name (the same in every run).
- :func:`controller_label`: the legend text a paper would print for a law and its
  parameters — ``fixed k = 0.1``, ``MIT rule, printed``, ``FL ζ = 0.7, b = 10``; a parameter
  of an adaptive law is named only where it differs from the paper's value.
- :func:`gain_names`: the two gains a law reports in ``kx``/``ky`` of its answer, by the
  law's own names (FL's are k1 = k3 and k2, eqs. 12–13, not kx/ky) and units.
- :data:`REFERENCE`: the reference's line — black, dashed, drawn over the robots' paths.
- :func:`series_styles`: colour by law, line style by the law's occurrence in a figure.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

#: the built-in laws' colours (Okabe–Ito)
LAW_COLORS: Mapping[str, str] = {
    "fixed": "#0072B2",  # blue
    "paper": "#D55E00",  # vermillion
    "mit": "#009E73",  # bluish green
    "fl": "#CC79A7",  # reddish purple
    "gainadapt": "#E69F00",  # orange
}
#: colours for the laws of plugins (Okabe–Ito's remaining ones, then Tol's muted)
PLUGIN_COLORS = ("#56B4E9", "#882255", "#999933", "#44AA99", "#332288", "#AA4499")
#: line styles of several curves of one law in one figure (second robot with the same law …)
LINESTYLES: tuple[Any, ...] = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)))
LINEWIDTH = 1.4
#: the reference: distinct from every law (black, dashed) and drawn over the robots' paths
#: (``zorder`` above matplotlib's lines, 2); ``gid`` names its group in an SVG
REFERENCE: Mapping[str, Any] = {
    "color": "black",
    "linestyle": (0, (5, 3)),
    "linewidth": 1.3,
    "zorder": 5,
    "label": "reference",
    "gid": "reference",
}
#: the events a report marks on the time axis: marker and colour per kind
EVENT_STYLES: Mapping[str, Mapping[str, str]] = {
    "switch": {"marker": "v", "color": "#444444"},
    "fallback": {"marker": "D", "color": "#D55E00"},
    "deadman": {"marker": "X", "color": "#B00020"},
    "fault": {"marker": "s", "color": "#7F3C8D"},
    "other": {"marker": ".", "color": "#777777"},
}

#: a law's name in a legend (a plugin's: its own name)
LAW_TITLES: Mapping[str, str] = {
    "fixed": "fixed",
    "paper": "MIT rule, printed",
    "mit": "MIT rule, normalised",
    "fl": "FL",
    "gainadapt": "gain-adaptive",
}
#: how a parameter is printed (the paper's notation, SPEC §2); others by their field name
SYMBOLS: Mapping[str, str] = {
    "gamma": "γ",
    "gamma_x": "γx",
    "gamma_y": "γy",
    "zeta": "ζ",
    "alpha": "α",
    "mu": "μ",
    "sigma": "σ",
    "tau_f": "τf",
    "kx0": "kx0",
    "ky0": "ky0",
    "a1": "a1",
    "b1": "b1",
    "am": "am",
}
#: per law: parameters always named (in this order), and those named only where they differ
#: from the law's defaults (the paper's values); a pair of equal x/y values prints once
_SHOWN: Mapping[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "fixed": (("kx", "ky"), ()),
    "paper": ((), ("kx0", "ky0", "gamma_x", "gamma_y", "a1", "a2", "b1", "b2")),
    "mit": ((), ("kx0", "ky0", "gamma", "am", "alpha", "k_min", "k_max")),
    "fl": (("zeta", "b"), ()),
    "gainadapt": (("kx", "ky"), ("mu", "sigma", "tau_f")),
}
#: x/y pairs printed as one value when equal: (x name, y name, joint name)
_PAIRS = (
    ("kx", "ky", "k"),
    ("kx0", "ky0", "k0"),
    ("gamma_x", "gamma_y", "γ"),
    ("a1", "a2", "a1,2"),
    ("b1", "b2", "b1,2"),
)


class Gain(NamedTuple):
    """One of the two gains a law reports (``key``: ``kx`` or ``ky`` of its answer)."""

    key: str
    name: str
    unit: str

    @property
    def axis_label(self) -> str:
        return f"{self.name} [{self.unit}]" if self.unit else self.name


_EQ6_GAINS = (Gain("kx", "kx", "1/s"), Gain("ky", "ky", "1/s"))
#: the gains per law; FL reports k1 (= k3) and k2 of eqs. (12)–(13) in kx/ky
GAINS: Mapping[str, tuple[Gain, Gain]] = {
    "fixed": _EQ6_GAINS,
    "paper": _EQ6_GAINS,
    "mit": _EQ6_GAINS,
    "gainadapt": _EQ6_GAINS,
    "fl": (Gain("kx", "k1 = k3", "1/s"), Gain("ky", "k2", "1/(m·s)")),
}


def law_color(law: str) -> str:
    """The colour of ``law`` in every figure: a built-in law's own, a plugin law's chosen
    from its name (CRC-32, not Python's salted ``hash``: the same in every process)."""
    if law in LAW_COLORS:
        return LAW_COLORS[law]
    return PLUGIN_COLORS[zlib.crc32(law.encode()) % len(PLUGIN_COLORS)]


def gain_names(law: str) -> tuple[Gain, Gain]:
    """The law's two reported gains with their names and units (a plugin's: kx, ky, no unit
    — the wire's names, since zentrack cannot know what they mean)."""
    return GAINS.get(law, (Gain("kx", "kx", ""), Gain("ky", "ky", "")))



def gain_heads(laws: Iterable[str]) -> dict[str, str]:
    """The heads of a table's ``kx`` and ``ky`` columns whose rows hold the final gains of
    ``laws``: each law's own names for them (FL: ``k1=k3`` and ``k2``, eqs. (12)–(13)), joined
    by ``/`` in order of appearance where the rows' laws name them differently."""
    names: dict[str, dict[str, None]] = {"kx": {}, "ky": {}}
    for law in laws:
        for g in gain_names(law):
            names[g.key][g.name.replace(" ", "")] = None
    return {key: "/".join(got) or key for key, got in names.items()}


def row_laws(rows: Iterable[Mapping[str, Any]], controllers: Controllers) -> list[str]:
    """The law whose final gains each metrics row holds: that of the last controller in its
    ``controller`` column (``a>b``: switched from a to b), by its robot's ``controllers``."""
    return [
        law_of(str(r.get("controller", "")).split(">")[-1], controllers.get(str(r.get("robot"))))
        for r in rows
    ]

def _num(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int | float):
        f = float(v)
        return f"{f:g}" if math.isfinite(f) else str(f)
    return str(v)


def _defaults(law: str) -> dict[str, Any]:
    """The default of every parameter of a known law (its dataclass's), {} for an unknown."""
    # imported here, not at the top: numpy only when this runs
    from zentrack.control.laws import laws

    lw = laws().get(law)
    if lw is None or not dataclasses.is_dataclass(lw.params_type):
        return {}
    return {
        f.name: f.default
        for f in dataclasses.fields(lw.params_type)
        if f.default is not dataclasses.MISSING
    }


def _as_dict(params: Any) -> dict[str, Any]:
    if params is None:
        return {}
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        return dataclasses.asdict(params)
    if isinstance(params, Mapping):
        return dict(params)
    raise TypeError(f"law parameters: expected a mapping or a dataclass, got {type(params).__name__}")


def controller_label(law: str, params: Any = None) -> str:
    """The legend text of a controller: its law's title and the parameters a reader needs
    (``params``: a law's parameter dataclass, or a scenario's ``params`` table of overrides —
    missing ones are the law's defaults).  A plugin law: its name and the parameters given."""
    given = _as_dict(params)
    defaults = _defaults(law)
    full = {**defaults, **given}
    always, noted = _SHOWN.get(law, ((), tuple(sorted(given))))
    names = [n for n in always if n in full]
    names += [n for n in noted if n in full and (n not in defaults or full[n] != defaults[n])]
    if law not in _SHOWN:  # a plugin's: what the scenario set, in its order
        names = [n for n in given]
    parts: list[str] = []
    done: set[str] = set()
    for n in names:
        if n in done:
            continue
        pair = next((p for p in _PAIRS if n in p[:2]), None)
        if pair is not None and pair[0] in full and pair[1] in full:
            x, y, joint = pair
            if full[x] == full[y]:
                parts.append(f"{joint} = {_num(full[x])}")
            else:
                parts.append(f"{SYMBOLS.get(x, x)} = {_num(full[x])}, {SYMBOLS.get(y, y)} = {_num(full[y])}")
            done.update((x, y))
            continue
        parts.append(f"{SYMBOLS.get(n, n)} = {_num(full[n])}")
        done.add(n)
    title = LAW_TITLES.get(law, law)
    if not parts:
        return title
    sep = ", " if "," in title else " "
    return title + sep + ", ".join(parts)


def series_styles(laws: Sequence[str]) -> list[dict[str, Any]]:
    """The line style of each curve of a figure, one per entry of ``laws`` (the curve's law):
    the law's colour; the first curve of a law solid, the next of the same law dashed …"""
    seen: dict[str, int] = {}
    out: list[dict[str, Any]] = []
    for law in laws:
        n = seen.get(law, 0)
        seen[law] = n + 1
        out.append(
            {
                "color": law_color(law),
                "linestyle": LINESTYLES[n % len(LINESTYLES)],
                "linewidth": LINEWIDTH,
            }
        )
    return out


def event_style(kind: str) -> Mapping[str, str]:
    """Marker and colour of an event kind on a time axis (unknown kinds: ``other``'s)."""
    return EVENT_STYLES.get(kind, EVENT_STYLES["other"])


#: Event kinds (wire ``Event.kind``) by the category a report marks them as; kinds not
#: listed (start, done, rejected …) are counted in the report, not drawn
EVENT_CATEGORIES: Mapping[str, str] = {
    "switch": "switch",
    "fallback": "fallback",
    "fallback_return": "fallback",
    "deadman": "deadman",
    "timeout": "deadman",
    "stopped": "deadman",
    "select_refused": "fault",
    "failed": "fault",
    "restarted": "fault",
    "hung": "fault",
    "tipped": "fault",
    "torque_limit": "fault",
    "plant_change": "fault",
}

#: controller name -> (law, parameters given) per robot: what a figure needs to label a curve
Controllers = Mapping[str, Mapping[str, tuple[str, Mapping[str, Any]]]]


def scenario_controllers(scenario: Mapping[str, Any] | None) -> dict[str, dict[str, tuple[str, dict[str, Any]]]]:
    """Per robot of a scenario table (a log's ``scenario``), its controllers' law and
    parameters by controller name; what does not look like one is skipped."""
    out: dict[str, dict[str, tuple[str, dict[str, Any]]]] = {}
    for r in (scenario or {}).get("robots", []) or []:
        if not isinstance(r, Mapping) or not isinstance(r.get("name"), str):
            continue
        ctl: dict[str, tuple[str, dict[str, Any]]] = {}
        for c in r.get("controllers", []) or []:
            if isinstance(c, Mapping) and isinstance(c.get("name"), str) and isinstance(c.get("law"), str):
                params = c.get("params")
                ctl[c["name"]] = (c["law"], dict(params) if isinstance(params, Mapping) else {})
        out[r["name"]] = ctl
    return out


def selected_sequence(selected: Sequence[str]) -> list[str]:
    """The controllers selected over a run, in order, each once per stretch."""
    seq: list[str] = []
    for s in selected:
        if not seq or seq[-1] != s:
            seq.append(s)
    return seq


def law_of(controller: str, controllers: Mapping[str, tuple[str, Mapping[str, Any]]] | None) -> str:
    """The law of a controller (a name not in ``controllers``: the name itself, as a run
    whose controllers are named after their laws — the paper scenarios — has them)."""
    got = (controllers or {}).get(controller)
    return got[0] if got is not None else controller


def run_label(
    selected: Sequence[str], controllers: Mapping[str, tuple[str, Mapping[str, Any]]] | None
) -> str:
    """A robot's legend text: :func:`controller_label` of each controller it ran, joined by
    `` → `` where it was switched; a controller of unknown law by its name."""
    parts = []
    for c in selected_sequence(selected):
        got = (controllers or {}).get(c)
        parts.append(controller_label(got[0], got[1]) if got is not None else c)
    return " → ".join(parts) or "?"


def main_law(
    selected: Sequence[str], controllers: Mapping[str, tuple[str, Mapping[str, Any]]] | None
) -> str:
    """The law a robot's curves are coloured by: that of the controller selected longest."""
    if not selected:
        return "?"
    counts: dict[str, int] = {}
    for s in selected:
        counts[s] = counts.get(s, 0) + 1
    return law_of(max(counts, key=lambda c: counts[c]), controllers)

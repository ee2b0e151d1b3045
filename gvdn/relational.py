"""Relational networks: who cares about whom, and so how the team reward is weighted.

``weights[i][j]`` in [0, 1] is the edge i -> j (agent i is vested in agent j; self-loops
allowed). The paper's team reward is ``r_team = sum_i sum_j w_ij r_j = sum_j c_j r_j``
with ``c_j = sum_i w_ij`` (``team_weights``), so G-VDN is VDN trained on that reward.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gvdn.checkpoint import parse_json, parse_toml, read_text_file
from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES

_SHORT = {name[0]: name for name in AGENT_NAMES}

# The paper's Fig. 2, reconstructed from its text (the figure is missing from the
# source); an exact planner confirms each makes the described crossing order optimal.
# fig2g's red self-loop of 0.18 was chosen by training (docs/fig2g-red.md): without it red's
# reward has zero team weight and red stays home; above about 0.2 green, red, blue is optimal.
PRESETS: dict[str, tuple[int, str, str]] = {
    "fig2a": (2, "R->R, B->B", "VDN, 2 agents (self-interest)"),
    "fig2b": (2, "R->R, R->B, B->B", "red cares about blue: blue crosses first"),
    "fig2c": (2, "R->R, B->R, B->B", "blue cares about red: red crosses first"),
    "fig2d": (3, "R->R, B->B, G->G", "VDN, 3 agents (self-interest)"),
    "fig2e": (3, "R->R, B->B, G->G, B->R, G->R", "red first, then green, then blue"),
    "fig2f": (3, "R->R, B->B, G->G, R->B, G->B", "blue first, then red and green"),
    "fig2g": (3, "R->R:0.18, R->B, R->G, B->B, B->G, G->G", "green, blue, red: red waits its turn"),
    "fig2h": (4, "R->R, B->B, G->G, Y->Y", "VDN, 4 agents (self-interest)"),
    "fig2i": (4, "R->R, B->B, G->G, Y->Y, R->Y, B->Y, G->Y", "yellow first, then blue"),
}
MAX_NETWORK_FILE_BYTES = 2**20
"""A network file is a few lines; anything over 1 MiB is refused unread."""
VDN_PRESETS = {2: "fig2a", 3: "fig2d", 4: "fig2h"}
_EDGE = re.compile(r"^\s*([A-Za-z]+)\s*->\s*([A-Za-z]+)\s*(?::\s*([^\s,]+))?\s*$")


def _agent_index(token: str, n_max: int = 4) -> int:
    key = token.strip().lower()
    name = _SHORT.get(key, key) if len(key) == 1 else key
    if name not in AGENT_NAMES[:n_max]:
        allowed = ", ".join(f"{n[0].upper()}/{n}" for n in AGENT_NAMES[:n_max])
        raise GvdnError(f"unknown agent {token!r} (known: {allowed})")
    return AGENT_NAMES.index(name)


def _in_switch_order(w: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """``w`` with rows and columns labelled ``names`` (the Switch colours in any order, or
    R/B/G/Y), reordered to the env's agent order: red, blue, green, yellow."""
    n = w.shape[0]
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise GvdnError(f"agent names must be a list such as {list(AGENT_NAMES[:n])}, got {names!r}")
    names = [str(x) for x in names]
    if len(names) != n:
        raise GvdnError(f"{len(names)} agent names for a {n}x{n} network")
    if len(set(names)) != n or not all(names):
        raise GvdnError(f"agent names must be distinct and non-empty, got {names}")
    index = [_agent_index(x) for x in names]
    if sorted(index) != list(range(n)):
        raise GvdnError(f"a {n}-agent Switch has agents {', '.join(AGENT_NAMES[:n])}; the names {names} are not those")
    order = [index.index(k) for k in range(n)]
    return w[np.ix_(order, order)]


def _is_number(x: object) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool | np.bool_)


def _check_numbers(weights: object) -> None:
    """Refuse weights numpy would quietly convert: booleans (``true`` -> 1.0) and strings (``"1"`` -> 1.0)."""
    if isinstance(weights, np.ndarray):
        if weights.dtype.kind not in "iuf":
            raise GvdnError(f"relational network weights must be numbers, got an array of {weights.dtype}")
        return
    if not isinstance(weights, list | tuple):
        return  # not a matrix: the shape check below says so
    for row in weights:
        entries = row.tolist() if isinstance(row, np.ndarray) else row
        if not isinstance(entries, list | tuple):
            entries = [entries]
        for x in entries:
            if not _is_number(x) and not isinstance(x, list | tuple | np.ndarray):
                raise GvdnError(f"relational network weights must be numbers in [0, 1], got {x!r:.40}")


def preset_key(name: str) -> str | None:
    """The preset a name means (``fig2i``, ``FIG2I``, ``i``), or None if it names none."""
    if not isinstance(name, str):
        return None
    key = name.strip().lower()
    key = f"fig2{key}" if len(key) == 1 else key
    return key if key in PRESETS else None


class RelationalNetwork:
    """A directed, weighted graph over the agents (a square matrix of edge weights).

    ``RelationalNetwork(weights, names=None)``: ``weights`` (n, n) with entries in
    [0, 1]; ``names`` default to the first n Switch colours. Immutable.
    """

    def __init__(self, weights: Sequence[Sequence[float]] | np.ndarray, names: Sequence[str] | None = None,
                 *, label: str | None = None, warn: bool = True) -> None:
        _check_numbers(weights)
        try:
            w = np.array(weights, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise GvdnError(f"relational network weights must be numbers: {exc}") from None
        if w.ndim != 2 or w.shape[0] != w.shape[1]:
            raise GvdnError(f"relational network weights must be a square matrix, got shape {w.shape}")
        n = w.shape[0]
        if not 2 <= n <= 4:
            raise GvdnError(f"Switch has 2-4 agents, but the network has {n}")
        if np.isnan(w).any():
            raise GvdnError("relational network weights contain NaN")
        if ((w < 0) | (w > 1)).any():
            bad = w[(w < 0) | (w > 1)][0]
            raise GvdnError(f"relational network weights must lie in [0, 1], got {bad:g}")
        if names is not None:
            w = _in_switch_order(w, names)
        names = tuple(AGENT_NAMES[:n])
        w.setflags(write=False)
        self._weights, self._names, self.label = w, names, label
        if warn:
            for j in np.flatnonzero(self.team_weights == 0):
                warnings.warn(f"{names[j]}'s reward has zero weight in the team reward", stacklevel=2)

    @property
    def weights(self) -> np.ndarray:
        """(n, n) edge weights, ``weights[i, j]`` for i -> j (read-only)."""
        return self._weights

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    @property
    def n_agents(self) -> int:
        return self._weights.shape[0]

    @property
    def team_weights(self) -> np.ndarray:
        """(n,) ``c_j = sum_i w_ij``: the weight of agent j's reward in the team reward."""
        return self._weights.sum(axis=0)

    @property
    def is_self_interest(self) -> bool:
        """True for plain VDN: self-loops of weight 1 only."""
        return bool(np.array_equal(self._weights, np.eye(self.n_agents)))

    def team_reward(self, rewards: np.ndarray) -> np.ndarray:
        """``r_team = sum_j c_j r_j`` over the last axis of ``rewards`` (..., n)."""
        return np.asarray(rewards) @ self.team_weights

    def edges(self) -> list[tuple[int, int, float]]:
        return [(int(i), int(j), float(self._weights[i, j])) for i, j in zip(*np.nonzero(self._weights), strict=True)]

    def to_string(self) -> str:
        """The short edge syntax, e.g. ``"R->R, R->B:0.5"``; parses back to the same network."""
        def short(i: int) -> str:
            return self._names[i][0].upper() if self._names == AGENT_NAMES[: self.n_agents] else self._names[i]

        parts = [f"{short(i)}->{short(j)}" + ("" if w == 1 else f":{w!r}") for i, j, w in self.edges()]
        return ", ".join(parts) if parts else "(no edges)"

    def to_dict(self) -> dict:
        return {"label": self.label, "names": list(self._names), "weights": self._weights.tolist()}

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RelationalNetwork) and self._names == other._names and bool(
            np.array_equal(self._weights, other._weights))

    def __hash__(self) -> int:
        return hash((self._names, self._weights.tobytes()))

    def __repr__(self) -> str:
        tag = f"{self.label}: " if self.label else ""
        return f"RelationalNetwork({tag}{self.to_string()})"

    # ---- constructors -------------------------------------------------------------

    @classmethod
    def preset(cls, name: str) -> RelationalNetwork:
        """One of the paper's Fig. 2 networks: ``fig2a`` ... ``fig2i`` (``a``..``i`` also work)."""
        key = preset_key(name)
        if key is None:
            raise GvdnError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
        n, spec, _ = PRESETS[key]
        net = cls.from_string(spec, n_agents=n, warn=False)
        return cls(net.weights, label=key)

    @classmethod
    def vdn(cls, n_agents: int) -> RelationalNetwork:
        """The self-interest network of plain VDN."""
        return cls.preset(VDN_PRESETS[n_agents]) if n_agents in VDN_PRESETS else cls(np.eye(n_agents))

    @classmethod
    def from_string(cls, spec: str, *, n_agents: int | None = None, warn: bool = True) -> RelationalNetwork:
        """Parse ``"R->B, R->R:0.5, B->B"`` (weight 1 when omitted; names R/B/G/Y or colours).

        The agent count is ``n_agents`` or else the highest agent named.
        """
        edges: dict[tuple[int, int], float] = {}
        for part in filter(None, (p.strip() for p in spec.split(","))):
            match = _EDGE.match(part)
            if not match:
                raise GvdnError(f"bad edge {part!r}: expected like 'R->B' or 'R->B:0.5'")
            src, dst = _agent_index(match[1]), _agent_index(match[2])
            try:
                weight = 1.0 if match[3] is None else float(match[3])
            except ValueError:
                raise GvdnError(f"bad weight in edge {part!r}") from None
            if (src, dst) in edges:
                raise GvdnError(f"duplicate edge {part!r}")
            edges[(src, dst)] = weight
        if not edges:
            raise GvdnError(f"no edges in network {spec!r}")
        highest = max(max(e) for e in edges) + 1
        n = max(highest, 2) if n_agents is None else n_agents
        if highest > n:
            raise GvdnError(f"network names agent {AGENT_NAMES[highest - 1]} but has only {n} agents")
        w = np.zeros((n, n))
        for (i, j), weight in edges.items():
            w[i, j] = weight
        return cls(w, warn=warn)

    @classmethod
    def from_file(cls, path: str | Path, *, n_agents: int | None = None) -> RelationalNetwork:
        """Read a TOML or JSON file with ``weights = [[...], ...]`` or ``edges = "R->B, ..."``
        (a string or a list of edge strings) and optionally ``names``.
        """
        path = Path(path)
        text = read_text_file(path, what="network file", max_bytes=MAX_NETWORK_FILE_BYTES)
        what = f"network file {path}"
        data = parse_json(text, what=what) if path.suffix.lower() == ".json" else parse_toml(text, what=what)
        if not isinstance(data, dict) or ("weights" in data) == ("edges" in data):
            raise GvdnError(f"network file {path} must have exactly one of 'weights' or 'edges'")
        unknown = sorted(set(data) - {"weights", "names", "edges"})
        if unknown:
            raise GvdnError(f"network file {path}: unknown key(s) {', '.join(map(repr, unknown))} (expected "
                            "'weights' with optional 'names', or 'edges')")
        if "edges" in data:
            edges = data["edges"]
            if isinstance(edges, str):
                edges = [edges]
            if not isinstance(edges, list) or not all(isinstance(e, str) for e in edges):
                raise GvdnError(f"network file {path}: 'edges' must be a string or a list of strings like 'R->B'")
            if "names" in data:
                raise GvdnError(f"network file {path}: 'names' goes with 'weights'; edges name the agents themselves")
            net = cls.from_string(", ".join(edges), n_agents=n_agents)
            return cls(net.weights, label=path.stem, warn=False)
        net = cls(data["weights"], data.get("names"), label=path.stem)
        if n_agents is not None and net.n_agents != n_agents:
            raise GvdnError(f"network file {path} has {net.n_agents} agents, expected {n_agents}")
        return net

    @classmethod
    def parse(cls, spec: str | RelationalNetwork, *, n_agents: int | None = None) -> RelationalNetwork:
        """A preset name, a path to a ``.toml``/``.json`` file, or an edge string."""
        if isinstance(spec, RelationalNetwork):
            net = spec
        elif not isinstance(spec, str) or not spec.strip():
            raise GvdnError("empty network: give a preset (fig2a..fig2i), a network file, or edges like 'R->B'")
        elif preset_key(spec) is not None:
            net = cls.preset(spec)
        elif "->" in spec:
            net = cls.from_string(spec, n_agents=n_agents)
        elif Path(spec).suffix.lower() in (".toml", ".json") or Path(spec).exists():
            net = cls.from_file(spec, n_agents=n_agents)
        else:
            raise GvdnError(
                f"{spec!r} is neither a preset ({', '.join(PRESETS)}), a network file, nor edges like 'R->B'")
        if n_agents is not None and net.n_agents != n_agents:
            raise GvdnError(f"network {spec!r} has {net.n_agents} agents, expected {n_agents}")
        return net


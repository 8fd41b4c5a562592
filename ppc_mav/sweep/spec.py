"""The sweep file: a base scenario, fixed overrides, and the parameters swept.

A sweep is read once into a :class:`Plan`, a picklable description from which
any run can be rebuilt on its own: :meth:`Plan.scenario` gives run ``i``'s
validated :class:`~ppc_mav.config.scenario.Scenario` and the sampled values
recorded with it. Run ``i``'s values depend only on the sweep seed and ``i``
(random parameter ``p`` of sample ``s`` draws from
``numpy.random.default_rng([seed, s, p])``), never on chunking, engine or
worker order, so any engine reproduces any run.

The values are applied to the base scenario's raw TOML table and the result
goes through the scenario loader, so every sampled value meets the same
checks as a hand-written file and errors name the key. The file format is
documented in ``docs/sweeps.md``.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl.dynamics import PLANTS

from ..config.loader import ConfigError, Where, read_toml
from ..config.scenario import Scenario, scenario_from_table

#: Distributions of one parameter; ``choice`` and ``grid`` list the values.
RANDOM_KINDS = ("uniform", "loguniform", "normal", "choice")
KINDS = RANDOM_KINDS + ("grid",)
#: How a drawn value changes the base value at the key.
OPS = ("value", "scale", "add")

_SWEEP_KEYS = ("base", "name", "samples", "seed", "chunk", "overrides", "param")
_PARAM_KEYS = ("key", "name") + OPS
_SEGMENT = re.compile(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)")


@dataclass(frozen=True)
class Param:
    """One swept parameter: where it goes, how it is drawn, how it is recorded.

    ``path`` is the parsed key (table names and array indices). ``args`` holds
    the distribution's arrays (``uniform``, ``loguniform``, ``normal``) or the
    listed values (``choice``, ``grid``). ``shape`` is the shape of one draw:
    ``()`` for one number applied to every element at the key, otherwise that
    of the key's value, each element drawn on its own.
    """

    key: str
    path: tuple
    name: str
    op: str
    kind: str
    args: tuple
    shape: tuple
    dtype: str  #: "float", "int", "bool" or "str": the type of the recorded columns

    @property
    def columns(self) -> tuple[str, ...]:
        """The table's columns for this parameter: ``name`` or ``name[i][j]`` per element."""
        if not self.shape:
            return (self.name,)
        return tuple(self.name + "".join(f"[{k}]" for k in idx) for idx in np.ndindex(*self.shape))

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS

    def draw(self, rng: np.random.Generator):
        """One random value: a Python scalar, or a numpy array of ``shape``."""
        if self.kind == "choice":
            return self.args[int(rng.integers(len(self.args)))]
        a, b = self.args
        if self.kind == "uniform":
            x = rng.uniform(a, b)
        elif self.kind == "loguniform":
            x = np.exp(rng.uniform(np.log(a), np.log(b)))
        else:
            x = rng.normal(a, b)
        return float(x) if np.ndim(x) == 0 else np.asarray(x, dtype=float)

    def cells(self, value) -> dict:
        """The recorded columns of one drawn ``value``."""
        if not self.shape:
            return {self.name: value}
        flat = np.asarray(value).reshape(-1).tolist()
        return dict(zip(self.columns, flat))


@dataclass(frozen=True)
class Plan:
    """A validated sweep: everything needed to rebuild any run (see module doc)."""

    source: str  #: the sweep file, for messages
    base_source: str  #: the base scenario file
    name: str
    base: dict  #: the base scenario's table with the overrides applied
    params: tuple[Param, ...]
    samples: int
    seed: int
    chunk: int | None  #: runs per batch; None: chosen from the run length (see :func:`auto_chunk`)
    digest: str  #: SHA-256 of the sweep definition and the base scenario's table
    definition: dict  #: the sweep table as read, for sweep.json

    @property
    def grid_params(self) -> tuple[Param, ...]:
        return tuple(p for p in self.params if p.kind == "grid")

    @property
    def grid_size(self) -> int:
        return math.prod(len(p.args) for p in self.grid_params)

    @property
    def total(self) -> int:
        """Runs in the sweep: every sample at every grid point."""
        return self.samples * self.grid_size

    @property
    def param_columns(self) -> tuple[str, ...]:
        return tuple(c for p in self.params for c in p.columns)

    def column_types(self) -> dict[str, str]:
        return {c: p.dtype for p in self.params for c in p.columns}

    def values(self, run: int) -> list:
        """The drawn value of each parameter for ``run`` (sample-major, grid fastest)."""
        if not 0 <= run < self.total:
            raise IndexError(f"run {run} is outside 0..{self.total - 1}")
        sample, point = divmod(run, self.grid_size)
        grid = self.grid_params
        at = dict(zip((p.name for p in grid), np.unravel_index(point, [len(p.args) for p in grid])))
        out = []
        for index, p in enumerate(self.params):
            if p.kind == "grid":
                out.append(p.args[int(at[p.name])])
            else:
                out.append(p.draw(np.random.default_rng([self.seed, sample, index])))
        return out

    def cells(self, run: int) -> dict:
        """The parameter columns of ``run``'s row."""
        row = {}
        for p, v in zip(self.params, self.values(run)):
            row.update(p.cells(v))
        return row

    def table(self, run: int) -> dict:
        """``run``'s scenario table: the base with each parameter applied in order."""
        doc = copy.deepcopy(self.base)
        for p, v in zip(self.params, self.values(run)):
            _apply(doc, self.base, p, v)
        return doc

    def scenario(self, run: int) -> Scenario:
        """``run``'s validated scenario; a bad sampled value is a ConfigError naming the key."""
        return scenario_from_table(self.table(run), f"{self.base_source} (run {run} of {self.source})")


def load_sweep(path: str | Path) -> Plan:
    """Read and validate a sweep file; every error names the file and key."""
    source = str(path)
    doc = read_toml(path)
    top = Where(source)
    for key in sorted(set(doc) - {"sweep"}):
        raise top.error(f"unknown table {key!r}; a sweep file holds one [sweep] table", key)
    if "sweep" not in doc or not isinstance(doc["sweep"], dict):
        raise top.error("is required", "sweep")
    sw = doc["sweep"]
    where = top.child("sweep")
    for key in sorted(set(sw) - set(_SWEEP_KEYS)):
        raise where.error(f"unknown key {key!r}; expected one of: {', '.join(_SWEEP_KEYS)}", key)
    if "base" not in sw:
        raise where.error("is required: the base scenario, relative to the sweep file", "base")
    if not isinstance(sw["base"], str):
        raise where.error(f"must be a string, got {sw['base']!r}", "base")
    base_path = Path(path).parent / sw["base"]
    name = sw.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise where.error(f"must be a non-empty string, got {name!r}", "name")
    samples = _int(sw, where, "samples", 1, minimum=1)
    seed = _int(sw, where, "seed", 0, minimum=0)
    chunk = _int(sw, where, "chunk", None, minimum=1)

    try:
        base_doc = read_toml(base_path)
    except ConfigError as exc:
        raise where.error(str(exc), "base") from None
    table = copy.deepcopy(base_doc)
    overrides = sw.get("overrides", {})
    if not isinstance(overrides, dict):
        raise where.error('must be a table of "dotted.key" = value', "overrides")
    ow = where.child("overrides")
    for key, value in _flatten(overrides):
        path_ = _parse_key(key, ow, key)
        _set(table, path_, value, ow, key)

    raw_params = sw.get("param", [])
    if not isinstance(raw_params, list) or not all(isinstance(p, dict) for p in raw_params):
        raise where.error("must be an array of tables: [[sweep.param]]", "param")
    params = tuple(_param(p, Where(source, f"sweep.param[{i}]"), table) for i, p in enumerate(raw_params))
    seen = {}
    for i, p in enumerate(params):
        if _is_metric(p.name):
            raise Where(source, f"sweep.param[{i}]").error(
                f"column name {p.name!r} is that of a metric; give the parameter another 'name'", "name"
            )
        if p.name in seen:
            raise Where(source, f"sweep.param[{i}]").error(
                f"column name {p.name!r} is also sweep.param[{seen[p.name]}]'s; give one a distinct 'name'", "name"
            )
        seen[p.name] = i
    if samples > 1 and not any(p.random for p in params):
        raise where.error(
            f"is {samples} but no parameter is random: every sample would repeat the same runs", "samples"
        )

    digest = hashlib.sha256(
        json.dumps({"sweep": sw, "base": base_doc}, sort_keys=True, default=str).encode()
    ).hexdigest()
    plan = Plan(
        source=source,
        base_source=str(base_path),
        name=name,
        base=table,
        params=params,
        samples=samples,
        seed=seed,
        chunk=chunk,
        digest=digest,
        definition=sw,
    )
    for point in range(min(plan.grid_size, 64)):  # sample 0 at each grid point: catches static mistakes now
        plan.scenario(point)
    return plan


def auto_chunk(plan: Plan, workers: int) -> int:
    """Runs per batch when the file does not say: at least four batches per
    worker so the pool stays busy, in whole blocks of the batch kernel's
    lanes, at most 1024. Memory does not set it: the compiled kernel folds
    the metrics in as it flies and keeps no time series, and runs it does
    not cover are flown one at a time."""
    from ..kernels.lanes import LANES

    by_balance = max(1, -(-plan.total // (4 * max(1, workers))))
    if by_balance > LANES:
        by_balance = -(-by_balance // LANES) * LANES
    return max(1, min(1024, by_balance))


# ------------------------------------------------------------------ parsing
def _int(table, where, key, default, minimum):
    v = table.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise where.error(f"must be an integer, got {v!r}", key)
    if v < minimum:
        raise where.error(f"must be >= {minimum}, got {v}", key)
    return v


def _is_metric(name: str) -> bool:
    from ..sim.batch import PER_AXIS_KEYS, SCALAR_KEYS

    head = name.split("[", 1)[0]
    return head in (*SCALAR_KEYS, "diverged_at_s", "engine") or head.split(".", 1)[0] in PER_AXIS_KEYS


def _flatten(table: dict, prefix: str = ""):
    """("a.b.c", value) for each leaf of a nested table (quoted and bare dotted keys alike)."""
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from _flatten(v, key)
        else:
            yield key, v


def _parse_key(key, where: Where, at: str) -> tuple:
    """``"plant.initial_state[0]"`` -> ``("plant", "initial_state", 0)``."""
    if not isinstance(key, str) or not key:
        raise where.error(f"must be a dotted key such as 'vehicle.params.inertia_kg_m2', got {key!r}", at)
    out = []
    for seg in key.split("."):
        m = _SEGMENT.fullmatch(seg)
        if not m:
            raise where.error(
                f"{key!r} is not a dotted key (segments of letters, digits, _ and -, optionally indexed as name[i])", at
            )
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return tuple(out)


def _dotted(path) -> str:
    text = ""
    for p in path:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else p)
    return text


_MISSING = object()


def _get(doc, path):
    node = doc
    for p in path:
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                return _MISSING
        elif not isinstance(node, dict) or p not in node:
            return _MISSING
        node = node[p]
    return node


def _set(doc, path, value, where: Where, at: str) -> None:
    """Put ``value`` at ``path``, creating missing tables; arrays must already hold the index."""
    node = doc
    for i, p in enumerate(path):
        last = i == len(path) - 1
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                raise where.error(f"{_dotted(path[:i])} has no element {p} in the base scenario", at)
        elif not isinstance(node, dict):
            raise where.error(f"{_dotted(path[:i])} is not a table in the base scenario", at)
        elif not last and p not in node:
            node[p] = {}
        if last:
            old = node[p] if (isinstance(p, int) or p in node) else _MISSING
            if isinstance(old, dict) and not isinstance(value, dict):
                raise where.error(f"{_dotted(path)} is a table in the base scenario, not a value", at)
            node[p] = copy.deepcopy(value)
        else:
            node = node[p]


def _leaf_path(path) -> tuple:
    """The key up to its first array index: the TOML value that holds the element."""
    for i, p in enumerate(path):
        if isinstance(p, int):
            return path[:i]
    return path


def _fallback(doc, path):
    """The value the loader would use at a key the table leaves out, or _MISSING.

    ``plant.params.X`` defaults to ``vehicle.params.X`` (the plant is the
    model except where it says otherwise), and ``vehicle.params.X`` to the
    airframe parameter class's default.
    """
    if len(path) >= 3 and path[:2] == ("plant", "params"):
        v = _get(doc, ("vehicle", "params") + path[2:])
        return v if v is not _MISSING else _fallback(doc, ("vehicle", "params") + path[2:])
    if len(path) == 3 and path[:2] == ("vehicle", "params"):
        entry = PLANTS.get(_get(doc, ("vehicle", "model")))
        if entry is not None:
            for f in dataclasses.fields(entry.params):
                if f.name == path[2] and f.default is not dataclasses.MISSING:
                    d = f.default
                    return list(d) if isinstance(d, tuple) else d
    return _MISSING


def _materialise(doc, base, path) -> None:
    """Copy the default of a left-out key (see :func:`_fallback`) into ``doc``.

    Defaults come from ``base``, the table before any swept parameter, so a
    factor on ``plant.params.X`` is relative to the base value even when
    ``vehicle.params.X`` is swept too.
    """
    leaf = _leaf_path(path)
    if _get(doc, leaf) is _MISSING:
        v = _fallback(base, leaf)
        if v is not _MISSING:
            node = doc
            for p in leaf[:-1]:
                node = node.setdefault(p, {})
            node[leaf[-1]] = copy.deepcopy(v)


def _numeric(x) -> bool:
    """A number or a (nested, rectangular) array of numbers."""
    if isinstance(x, bool):
        return False
    if isinstance(x, (int, float)):
        return math.isfinite(x)
    if isinstance(x, list) and x:
        try:
            arr = np.asarray(x)
        except ValueError:
            return False
        return arr.dtype.kind in "if" and bool(np.all(np.isfinite(arr))) and all(_numeric(e) for e in x)
    return False


def _apply(doc, base, p: Param, value) -> None:
    _materialise(doc, base, p.path)
    where = Where(p.key)
    if p.op == "value":
        current = _get(doc, p.path)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif _numeric(value) and isinstance(current, list) and _numeric(current):
            value = np.full(np.shape(current), float(value)).tolist()  # one number for every element
        _set(doc, p.path, value, where, p.key)
        return
    current = np.asarray(_get(doc, p.path), dtype=float)
    new = current * value if p.op == "scale" else current + value
    _set(doc, p.path, new.tolist() if new.ndim else float(new), where, p.key)


def _param(raw: dict, where: Where, table: dict) -> Param:
    for key in sorted(set(raw) - set(_PARAM_KEYS)):
        raise where.error(f"unknown key {key!r}; expected 'key', optional 'name', and one of: {', '.join(OPS)}", key)
    if "key" not in raw:
        raise where.error("is required: the dotted key into the scenario, e.g. 'vehicle.params.inertia_kg_m2'", "key")
    key = raw["key"]
    path = _parse_key(key, where, "key")
    name = raw.get("name", key)
    if not isinstance(name, str) or not name or any(c in name for c in ',\n"') or name == "run":
        raise where.error(
            f"must be a non-empty string without commas, quotes or newlines, and not 'run'; got {name!r}", "name"
        )
    ops = [op for op in OPS if op in raw]
    if len(ops) != 1:
        raise where.error(f"needs exactly one of {', '.join(OPS)}, got {ops or 'none'}")
    op = ops[0]
    dist = raw[op]
    dw = where.child(op)
    if not isinstance(dist, dict) or len(dist) != 1:
        raise dw.error(
            f"must be a table with one distribution, e.g. {{ uniform = [0.8, 1.2] }}; one of: {', '.join(KINDS)}"
        )
    ((kind, args),) = dist.items()
    if kind not in KINDS:
        raise dw.error(f"unknown distribution {kind!r}; one of: {', '.join(KINDS)}", kind)

    # The key must exist (or have a default) when its value is changed.
    scratch = copy.deepcopy(table)
    _materialise(scratch, table, path)
    current = _get(scratch, path)
    if current is _MISSING and (op != "value" or _leaf_path(path) != path):
        if _get(scratch, _leaf_path(path)) is not _MISSING:
            raise where.error(f"{key!r}: index out of range in the base scenario", "key")
        raise where.error(
            f"{key!r} is not in the base scenario and has no default to {op}; set it under [sweep.overrides] first",
            "key",
        )
    if op != "value" and not _numeric(current):
        raise where.error(f"{key!r} holds {current!r} in the base scenario: only numbers can be {op}d", "key")
    target = np.shape(current) if _numeric(current) else None

    if kind in ("choice", "grid"):
        if not isinstance(args, list) or not args:
            raise dw.error("must be a non-empty array of values", kind)
        shapes = set()
        for i, v in enumerate(args):
            if _numeric(v):
                shapes.add(("num", np.shape(v)))
            elif isinstance(v, (bool, str)) and op == "value":
                if isinstance(v, str) and "\n" in v:
                    raise dw.error(f"element {i} must not contain a newline", kind)
                shapes.add((type(v).__name__, ()))
            else:
                allowed = "finite numbers or arrays of them" + ("" if op != "value" else ", strings or booleans")
                raise dw.error(f"element {i} must be one of: {allowed}; got {v!r}", kind)
        if len(shapes) != 1:
            raise dw.error("elements must all be of one kind and shape", kind)
        ((what, shape),) = shapes
        if what == "num":
            dtype = "int" if not shape and all(isinstance(x, int) for x in args) else "float"
            values = tuple(args) if not shape else tuple(np.asarray(v, dtype=float) for v in args)
        else:
            dtype, values = what, tuple(args)
        if kind == "grid" and len(set(map(repr, args))) != len(args):
            raise dw.error("lists a value twice", kind)
        param_args = values
    else:
        if not (isinstance(args, list) and len(args) == 2 and all(_numeric(a) for a in args)):
            names = {"uniform": "[low, high]", "loguniform": "[low, high]", "normal": "[mean, std]"}[kind]
            raise dw.error(f"must be {names}, each a number or an array shaped like the value", kind)
        a, b = (np.asarray(x, dtype=float) for x in args)
        try:
            shape = np.broadcast_shapes(a.shape, b.shape)
        except ValueError:
            raise dw.error(f"the two arrays differ in shape: {a.shape} and {b.shape}", kind) from None
        if kind in ("uniform", "loguniform") and np.any(a > b):
            raise dw.error("needs low <= high", kind)
        if kind == "loguniform" and np.any(a <= 0):
            raise dw.error("needs low > 0", kind)
        if kind == "normal" and np.any(b < 0):
            raise dw.error("needs std >= 0", kind)
        if shape:
            a, b = np.broadcast_to(a, shape).copy(), np.broadcast_to(b, shape).copy()
            param_args = (a, b)
        else:
            param_args = (float(a), float(b))
        dtype = "float"
    if shape and target is not None and shape != target:
        raise dw.error(f"gives values of shape {list(shape)}, {key!r} has shape {list(target)}", kind)
    if shape and target is None and op == "value" and current is not _MISSING:
        raise dw.error(f"gives arrays, {key!r} holds {current!r}", kind)
    return Param(key=key, path=path, name=name, op=op, kind=kind, args=param_args, shape=tuple(shape), dtype=dtype)

"""Radius schedules: the merge radius r_i of iteration i = 1, 2, ...

A schedule of your own is a plain Python function (it runs once per iteration), in one of two
forms, told apart by its parameters:

    f(i, r1, alpha) -> r_i
        a pure function of i, like the built-ins (engine/params.py radius_at): iterations can run
        anywhere in any order (chunks on Dask workers, resumed runs);
    f(i, r1, alpha, state) -> r_i
        an adaptive schedule. `state` is a dict that lives through the render: before iteration
        i > 1 vmlab sets state["photons"], the light vertices the previous iteration stored (its
        photon count, the merge grid's size), and state["radius"], its radius r_{i-1}; at i = 1
        the dict is empty. The schedule may keep keys of its own there (identifiers; numbers or
        numpy arrays, which a checkpoint stores). Iteration i then depends on the ones before, so
        the render is sequential like sppm's: its iterations run in order, on one machine (an
        experiment on Dask renders each run's checkpoints in order and keeps the state with them).

r1 is the first radius in scene units (--radius, or --radius-factor times the scene's radius),
alpha the --alpha setting (the schedule may ignore it). Every r_i is checked: a positive finite
number, else a VmlabError naming the schedule, the iteration and the value.

Settings, checkpoints and Dask tasks carry the schedule by its reference ("module:function"), from
which each process loads it, never by the function object.
"""

import functools
import inspect
import math
import numbers

import numpy as np

from ..engine.params import SCHEDULES, radius_at
from ..errors import VmlabError
from . import is_reference, load_function
from .kernels import absolute

KEY = "--schedule"
ENGINE_KEYS = ("photons", "radius")  # what vmlab writes into a state before each iteration


def describe(spec):
    """A schedule's name as settings and metadata show it."""
    if isinstance(spec, str):
        return spec
    return f"{getattr(spec, '__module__', '?')}:{getattr(spec, '__qualname__', repr(spec))}"


@functools.cache
def _load(reference, key):
    return load_function(reference, "radius schedule", key)


def schedule_function(spec, key=KEY):
    """(function, keeps_state) of a setting's value: a built-in name (None, False), a reference or
    a callable."""
    if isinstance(spec, str) and not is_reference(spec):
        if spec not in SCHEDULES:
            raise VmlabError(
                f"{key}: unknown radius schedule {spec!r}; allowed: {', '.join(SCHEDULES)} "
                "or module:function (docs/extending.md)"
            )
        return None, False
    func = _load(spec, key) if isinstance(spec, str) else spec
    if not callable(func):
        raise VmlabError(f"{key}: expected a radius schedule's name or function, got {spec!r}")
    return func, _arity(func, describe(spec), key) == 4


def normalise_reference(reference, key=KEY):
    """A schedule's reference as settings keep it (absolute), once it loads with a schedule's
    signature."""
    reference = absolute(reference)
    schedule_function(reference, key)
    return reference


def keeps_state(spec, key=KEY):
    """Whether the schedule is adaptive (f(i, r1, alpha, state)): its iterations run in order."""
    return schedule_function(spec, key)[1]


def _arity(func, name, key):
    try:
        params = list(inspect.signature(func).parameters.values())
    except (TypeError, ValueError):  # a builtin without a signature: taken as f(i, r1, alpha)
        return 3
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    required = [p for p in params if p.default is p.empty and p.kind not in (p.VAR_KEYWORD,)]
    if len(positional) in (3, 4) and len(required) <= len(positional) == len(params):
        return len(positional)
    raise VmlabError(
        f"{key} {name}: a radius schedule is f(i, r1, alpha) or f(i, r1, alpha, state) "
        f"(docs/extending.md), not {getattr(func, '__name__', name)}{inspect.signature(func)}"
    )


def checked(radius, name, i, key=KEY):
    """radius as a float, if it is a positive finite number."""
    ok = isinstance(radius, numbers.Real) and not isinstance(radius, bool)
    ok = ok or (isinstance(radius, np.ndarray) and radius.shape == () and radius.dtype.kind == "f")
    if ok and math.isfinite(float(radius)) and float(radius) > 0.0:
        return float(radius)
    raise VmlabError(
        f"{key} {name}: iteration {i} got radius {radius!r}; a radius is a positive finite number"
    )


class Schedule:
    """The radii of one render: radius(i). A built-in or pure schedule is a function of i; an
    adaptive one is called in order of i with its state, and observe(i, photons) after each
    iteration tells it what the engine saw. snapshot() and restore() keep the state across a
    checkpoint (as engine/sppm.py's Sppm does)."""

    def __init__(self, spec, r1, alpha, key=KEY):
        self.spec, self.name, self.r1, self.alpha, self.key = spec, describe(spec), r1, alpha, key
        self.func, self.keeps_state = schedule_function(spec, key)
        self.state, self.last, self.radii = {}, 0, {}

    def radius(self, i):
        if self.func is None:
            return radius_at(i, self.r1, self.alpha, self.spec)
        if not self.keeps_state:
            return checked(self.func(i, self.r1, self.alpha), self.name, i, self.key)
        if i not in self.radii:
            if i != self.last + 1:
                raise VmlabError(
                    f"{self.key} {self.name}: an adaptive schedule (it keeps a state) renders its "
                    f"iterations in order; iteration {i} was asked for after {self.last}"
                )
            self.radii = {i: checked(self._call(i), self.name, i, self.key)}
        return self.radii[i]

    def _call(self, i):
        r = self.func(i, self.r1, self.alpha, self.state)
        for k, v in self.state.items():
            if not (isinstance(k, str) and k.isidentifier()) or not isinstance(
                v, (numbers.Number, np.ndarray)
            ):
                raise VmlabError(
                    f"{self.key} {self.name}: its state holds {k!r}: {v!r}; keys are identifiers, "
                    "values numbers or numpy arrays (a checkpoint stores them)"
                )
        return r

    def observe(self, i, photons):
        """After iteration i, which stored `photons` light vertices: iteration i + 1's state."""
        if self.keeps_state:
            self.state["photons"], self.state["radius"] = int(photons), self.radius(i)
            self.last = i

    def snapshot(self):
        # "schedule-" and a key: no identifier of the schedule's own can be "schedule-iterations"
        out = {f"schedule-{k}": np.asarray(v) for k, v in self.state.items()}
        out["schedule-iterations"] = np.array(self.last)
        return out

    def restore(self, snapshot):
        """Continue from a snapshot(): the next iteration is its count + 1."""
        self.last, self.radii = int(snapshot["schedule-iterations"]), {}
        self.state = {
            k[len("schedule-") :]: (a.item() if a.shape == () else np.array(a))
            for k, a in ((k, np.asarray(v)) for k, v in snapshot.items())
            if k.startswith("schedule-") and k != "schedule-iterations"
        }


__all__ = ["ENGINE_KEYS", "Schedule", "checked", "keeps_state", "schedule_function"]

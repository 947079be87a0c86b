"""A reaction network read from a GillesPy2 model or an SBML file, compiled to numba.

The network is kept as plain data (species, parameter values, stoichiometry, one propensity
expression per reaction) so that a timestepper holding it pickles to worker processes; the
compiled kernels are generated from that data as Python source, written once to a cache
folder (numba caches machine code per source file) and imported in each process.

Units follow GillesPy2's SSA: species are counts, ``vol`` is the system volume, and a
mass-action rate constant k is volume independent. A reaction with reactant stoichiometries
s_i has the propensity ``k vol prod_i n_i (n_i - 1) ... (n_i - s_i + 1) / vol^s_i`` (GillesPy2's
own for orders up to 2) and the deterministic rate ``k prod_i x_i^s_i`` in concentrations
x = n / vol. A custom propensity a(n) is used as written for the SSA; its mean field is
``a(vol x) / vol``, exact as vol grows for density-dependent laws (a Hill function of n/vol,
times vol) and the drift at the given volume otherwise.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import logging
import math
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.errors import InputError
from coarseframe_reaction_network import rng

RNG_DIGEST = hashlib.sha256(Path(rng.__file__).read_bytes()).hexdigest()[:20]
"""Named in every generated kernel: numba caches a kernel per source file and does not see the
random-number module it inlines, so a change of that module must make a new kernel file."""

FUNCTIONS = {"pow": "math.pow", "exp": "math.exp", "log": "math.log", "ln": "math.log",
             "sqrt": "math.sqrt", "abs": "abs", "min": "min", "max": "max"}
"""Functions a rate law may call, and what they compile to."""

CONSTANTS = {"e": repr(math.e), "pi": repr(math.pi)}

OPERATORS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}


class _Translator:
    """Rewrites a rate-law expression into numba source: species become ``species(i)``,
    parameters ``k[j]``; anything but arithmetic, numbers and :data:`FUNCTIONS` is refused."""

    def __init__(self, reaction: str, species: dict[str, str], parameters: dict[str, str]
                 ) -> None:
        self.reaction, self.species, self.parameters = reaction, species, parameters

    def refuse(self, what: str) -> InputError:
        return InputError(f"reaction {self.reaction!r}: cannot compile its rate law ({what}); "
                          "supported: + - * / ** ^, numbers, species, parameters, vol, "
                          + ", ".join(sorted(FUNCTIONS)))

    def __call__(self, text: str) -> str:
        try:
            tree = ast.parse(str(text).replace("^", "**"), mode="eval")
        except SyntaxError:
            raise self.refuse(f"not an expression: {text!r}") from None
        return self.visit(tree.body)

    def visit(self, node: ast.AST) -> str:
        if isinstance(node, ast.BinOp) and type(node.op) in OPERATORS:
            return f"({self.visit(node.left)} {OPERATORS[type(node.op)]} {self.visit(node.right)})"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            return f"({'-' if isinstance(node.op, ast.USub) else '+'}{self.visit(node.operand)})"
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return repr(float(node.value))
        if isinstance(node, ast.Name):
            for table in (self.species, self.parameters, {"vol": "vol"}, CONSTANTS):
                if node.id in table:
                    return table[node.id]
            raise self.refuse(f"unknown name {node.id!r}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in FUNCTIONS and not node.keywords:
            args = ", ".join(self.visit(arg) for arg in node.args)
            return f"{FUNCTIONS[node.func.id]}({args})"
        raise self.refuse(f"{ast.unparse(node)!r} is not supported")


@attrs.frozen(cache_hash=True)
class Network:
    """Species, parameters and reactions of a well-mixed network, with generated kernels."""

    name: str
    species: tuple[str, ...]
    initial_counts: tuple[int, ...]
    parameters: tuple[str, ...]
    values: tuple[float, ...]
    volume: float
    reactions: tuple[str, ...]
    stoichiometry: NDArray[np.int64] = attrs.field(eq=False)
    """(reactions, species) net change of each reaction."""
    laws: tuple[tuple[str, tuple[tuple[str, int], ...], str, bool], ...] = attrs.field(
        repr=False)
    """(name, reactant stoichiometries, rate law, whether it is mass action) per reaction."""

    def check_species(self, names: str) -> tuple[int, ...]:
        """Indices of comma-separated species ``names`` (all species when empty)."""
        chosen = [n.strip() for n in names.split(",") if n.strip()] or list(self.species)
        for name in chosen:
            if name not in self.species:
                raise InputError(f"species {name!r} is not in model {self.name!r}; it has: "
                                 + ", ".join(self.species))
        if len(set(chosen)) < len(chosen):
            raise InputError(f"species {names!r} names a species twice")
        return tuple(self.species.index(n) for n in chosen)

    def check_parameter(self, name: str) -> int:
        """Index of parameter ``name`` (the model's first parameter when empty)."""
        if not self.parameters:
            raise InputError(f"model {self.name!r} has no parameter to continue in")
        name = name.strip() or self.parameters[0]
        if name not in self.parameters:
            raise InputError(f"parameter {name!r} is not in model {self.name!r}; it has: "
                             + ", ".join(self.parameters))
        return self.parameters.index(name)

    def source(self, parameter: int) -> str:
        """The generated numba module (propensities, SSA loop, deterministic rates) with
        every parameter but ``k[parameter]`` written in as a constant: compiled constants
        (a Hill exponent 2.0 becomes a square) made the toggle switch's SSA 3x faster."""
        names = {name: f"k[{j}]" if j == parameter else repr(value)
                 for j, (name, value) in enumerate(zip(self.parameters, self.values,
                                                       strict=True))}
        return _compile(self.name, self.species, names, self.laws, self.stoichiometry)

    def kernels(self, parameter: int) -> ModuleType:
        """The compiled module with ``parameter`` left variable (generated once per machine,
        then cached)."""
        module = _LOADED.get((self, parameter))
        if module is None:
            source = self.source(parameter)
            digest = hashlib.sha256(source.encode()).hexdigest()[:20]
            module = _LOADED[self, parameter] = _import(source, f"network_{digest}")
        return module


_LOADED: dict[tuple[Network, int], ModuleType] = {}


def cache_folder() -> Path:
    """Where generated kernels live: ``$COARSEFRAME_CACHE`` or ``~/.cache/coarseframe``."""
    root = os.environ.get("COARSEFRAME_CACHE") or Path.home() / ".cache" / "coarseframe"
    return Path(root) / "reaction-network"


def _import(source: str, name: str) -> ModuleType:
    """Write ``source`` as ``name.py`` in the cache folder (atomically, once: numba's cache
    is keyed on the file's time stamp) and import it."""
    folder = cache_folder()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.py"
    if not path.exists() or path.read_text() != source:
        handle, temporary = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(handle, "w") as stream:
            stream.write(source)
        os.replace(temporary, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache rebuilds a kernel's globals by module name
    spec.loader.exec_module(module)
    return module


KERNEL_TEMPLATE = '''"""Generated by coarseframe-reaction-network for {name!r}: do not edit."""
# random numbers: coarseframe_reaction_network.rng, source digest {rng_digest}
import math

import numba
import numpy as np

from coarseframe_reaction_network.rng import exponential, seed_state, uniform


@numba.njit(nogil=True, cache=True)
def propensities(n, k, vol, a):
{propensities}


@numba.njit(nogil=True, cache=True)
def ssa(n, k, vol, horizon, state):
    """Exact SSA (Gillespie's direct method) from counts n over horizon, drawing from the
    xoshiro256++ state; n and state are updated in place. Returns the number of events."""
    a = np.empty({reactions})
    propensities(n, k, vol, a)
    t = 0.0
    events = 0
    while True:
        total = 0.0
        for j in range({reactions}):
            total += a[j]
        if total <= 0.0:
            break
        t += exponential(state) / total
        if t > horizon:
            break
        target = uniform(state) * total
        # the first reaction whose cumulative propensity exceeds target fires: its count
        # changes, then the propensities it makes stale (the dependency graph)
        cumulative = a[0]
{fire}
        events += 1
    return events


@numba.njit(nogil=True, cache=True)
def ensemble(start, k, vol, horizon, prefix, indices, chosen, out):
    """Realizations ``indices`` from the counts ``start``, realization i seeded by
    seed_state(prefix, i); out[r] = its chosen species' counts / vol. Returns the events."""
    n = np.empty_like(start)
    state = np.empty(4, dtype=np.uint64)
    events = 0
    for r in range(indices.size):
        n[:] = start
        seed_state(prefix, indices[r], state)
        events += ssa(n, k, vol, horizon, state)
        for c in range(chosen.size):
            out[r, c] = n[chosen[c]] / vol
    return events


@numba.njit(nogil=True, cache=True)
def rates(x, k, vol, r):
    """Deterministic reaction rates (per unit volume) at concentrations x."""
{rates}
'''


def _falling(count: str, order: int) -> str:
    """n (n - 1) ... (n - order + 1), the number of ordered reactant tuples."""
    return " * ".join(f"({count} - {m}.0)" if m else count for m in range(order))


def _compile(name: str, species: tuple[str, ...], parameters: dict[str, str],
             reactions: tuple[tuple[str, tuple[tuple[str, int], ...], str, bool], ...],
             stoichiometry: NDArray[np.int64]) -> str:
    """The generated module: one line per reaction in ``propensities`` and ``rates``, and
    in the SSA loop, per reaction, the test that selects it (one chain of comparisons with
    the running cumulative propensity), its count changes and the propensity lines its
    firing makes stale (a dependency graph): one multiway branch per event, no loop over
    species."""
    counts = {s: f"float(n[{i}])" for i, s in enumerate(species)}
    amounts = {s: f"(x[{i}] * vol)" for i, s in enumerate(species)}
    concentrations = {s: f"x[{i}]" for i, s in enumerate(species)}
    stochastic, deterministic, reads = [], [], []
    for j, (label, reactants, law, mass_action) in enumerate(reactions):
        reads.append({s for s, _ in reactants} if mass_action else
                     {node.id for node in ast.walk(ast.parse(law.replace("^", "**")))
                      if isinstance(node, ast.Name) and node.id in counts})
        if mass_action:
            rate = _Translator(label, {}, parameters)(law)
            order = sum(o for _, o in reactants)
            factors = [_falling(counts[s], o) for s, o in reactants]
            scale = "vol" if order == 0 else ("" if order == 1 else f"vol ** {1 - order}")
            propensity = " * ".join([rate, *factors, *([scale] if scale else [])])
            mean = " * ".join([rate, *(f"{concentrations[s]} ** {o}" if o > 1 else
                                       concentrations[s] for s, o in reactants)])
        else:
            propensity = _Translator(label, counts, parameters)(law)
            mean = f"{_Translator(label, amounts, parameters)(law)} / vol"
        stochastic.append(f"    a[{j}] = max({propensity}, 0.0)  # {label}")
        deterministic.append(f"    r[{j}] = {mean}  # {label}")
    fire = []
    for j, change in enumerate(stoichiometry):
        moved = {species[i] for i in np.flatnonzero(change)}
        counts_changed = [f"            n[{i}] += {int(change[i])}"
                          for i in np.flatnonzero(change)]
        stale = [f"        {line}" for line, needs in zip(stochastic, reads, strict=True)
                 if needs & moved]
        test = ("if target < cumulative:" if j == 0 else "else:" if j == len(stoichiometry) - 1
                else f"elif target < (cumulative := cumulative + a[{j}]):")
        fire += [f"        {test}", *(counts_changed + stale or ["            pass"])]
    if len(stoichiometry) == 1:  # one reaction: it always fires
        fire = [line[4:] for line in fire[1:]]
    return KERNEL_TEMPLATE.format(name=name, propensities="\n".join(stochastic) or "    pass",
                                  rates="\n".join(deterministic) or "    pass",
                                  fire="\n".join(fire) or "        pass",
                                  reactions=len(reactions), rng_digest=RNG_DIGEST)


def from_gillespy2(model: Any, volume: float | None = None) -> Network:
    """The network of a ``gillespy2.Model`` (its own volume unless ``volume`` is given).

    :raises InputError: a rate law that cannot be compiled, naming the reaction; events,
        rules or function definitions, which the SSA here does not run.
    """
    for kind in ("listOfEvents", "listOfRateRules", "listOfAssignmentRules",
                 "listOfFunctionDefinitions"):
        if getattr(model, kind, None):
            raise InputError(f"model {model.name!r} has {kind[6:]} "
                             f"({', '.join(getattr(model, kind))}): only reactions are supported")
    model._resolve_all_parameters()
    species = tuple(model.listOfSpecies)
    parameters = tuple(model.listOfParameters)
    reactions, nu = [], np.zeros((len(model.listOfReactions), len(species)), dtype=np.int64)
    for j, (label, reaction) in enumerate(model.listOfReactions.items()):
        reactants = {_name(s): int(o) for s, o in reaction.reactants.items()}
        for s, o in reactants.items():
            nu[j, species.index(s)] -= o
        for s, o in reaction.products.items():
            nu[j, species.index(_name(s))] += int(o)
        if reaction.massaction:
            law = reaction.marate.name if hasattr(reaction.marate, "name") else reaction.marate
            reactions.append((label, tuple(reactants.items()), str(law), True))
        else:
            reactions.append((label, (), reaction.propensity_function, False))
    size = float(model.volume if volume is None else volume)
    if not (math.isfinite(size) and size > 0):
        raise InputError(f"volume = {size!r} must be a positive number")
    return Network(name=model.name, species=species,
                   initial_counts=tuple(int(round(float(s.initial_value)))
                                        for s in model.listOfSpecies.values()),
                   parameters=parameters,
                   values=tuple(float(p.value) for p in model.listOfParameters.values()),
                   volume=size, reactions=tuple(label for label, *_ in reactions),
                   stoichiometry=nu, laws=tuple(reactions))


def _name(species: Any) -> str:
    return species if isinstance(species, str) else species.name


def import_gillespy2() -> ModuleType:
    """The ``gillespy2`` module, imported without its side effect on logging: its numpy
    solvers add a handler to the root logger and set its level at import, so that every
    warning of the program (coarseframe's included) came out twice, once in their format."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        import gillespy2
    finally:
        root.handlers[:] = handlers
        root.setLevel(level)
    return gillespy2


def load_model(source: str) -> Any:
    """A ``gillespy2.Model`` from an SBML file (GillesPy2's import) or from ``module:attribute``
    naming a model or a function returning one."""
    gillespy2 = import_gillespy2()

    if ":" in source and not Path(source).exists():
        module_name, _, attribute = source.partition(":")
        try:
            target = getattr(importlib.import_module(module_name), attribute)
        except (ImportError, AttributeError) as exc:
            raise InputError(f"model = {source!r}: cannot import it ({exc})") from None
        model = target() if callable(target) and not isinstance(target, gillespy2.Model) \
            else target
        if not isinstance(model, gillespy2.Model):
            raise InputError(f"model = {source!r} gave a {type(model).__name__}, "
                             "not a gillespy2.Model")
        return model
    if not Path(source).is_file():
        raise InputError(f"model = {source!r}: no such SBML file (or give module:attribute)")
    model, errors = gillespy2.import_SBML(source, report_silently_with_sbml_error=True)
    if model is None:
        raise InputError(f"model = {source!r}: SBML import failed: " + "; ".join(errors))
    return model

"""``HoverSpec``: the one description of a hover problem that everything builds from.

``HoverProblem``, the CLI's model options, comparison and benchmark configs and dataset
configs all hold a ``HoverSpec`` and build the problem from it; run metadata and dataset
cards store its ``identity()``. It is frozen, validated on construction (``ConfigError``
naming the field) and round-trips through plain dicts (JSON) and TOML::

    >>> spec = HoverSpec(mass_g=20.0, space="scaling-law")
    >>> HoverSpec.from_dict(spec.to_dict()) == spec
    True
    >>> problem = spec.build()                                  # a HoverProblem

Fields (display units, as on the command line):

* ``mass_g`` body mass [g]; ``re_max`` the Reynolds-number limit (P39);
* ``space``: ``"table1"`` (the paper's Table 1 as printed, the default) or
  ``"scaling-law"`` (L and C_R from the body-mass law, +- ``sigma``; docs/model.md §7);
  ``bounds``: sub-box overrides ``((name, lower, upper), ...)`` on top of it (a parameter
  name such as ``"f"`` or its column ``"f_hz"``);
* ``scheme``, ``n_span``, ``n_time``, ``n_fine``: the quadrature (None: the scheme's
  default, see ``wingbo.physics.Resolution``);
* ``dtype`` (``"float64"`` or ``"float32"``) and ``device`` (``"cpu"``, ``"cuda"``,
  ``"cuda:N"``): where the model runs; the device is not part of the identity (a run may
  be resumed on another device);
* ``compile``: evaluate through ``torch.compile``;
* ``penalty_lift``, ``penalty_re``: r and s of the paper's exterior penalty (P51);
* ``reparametrise_re`` (default off): the optimiser's frequency coordinate becomes
  ``s = f / min(f_max, f_Re)`` in [0, 1], where ``f_Re`` is the frequency at which Re =
  ``re_max`` for the other variables (Re is linear in f, docs/model.md §4.1), so that
  ``Re <= re_max`` holds by construction for every point of the unit cube. The problem, its
  optimum and every recorded design (display units, the physical f) are the same; only the
  map from the unit cube onto the designs changes (``HoverProblem.designs_from_unit``);
* ``flat_wing`` (default off): the flat (untwisted) wing, ``theta_tip = theta_root``: the
  problem has 7 variables (``theta_tip_deg`` is not one of them; both angles take the
  optimiser's ``theta_root_deg``, inside the intersection of their boxes, which are the same:
  0..90 deg); records and tables still show all 8 design columns;
* ``objectives``: what is minimised: ``("power",)`` (P*, the default) or two or more of
  ``power`` (P* [W/g]), ``tip_radius`` (R = r0 + L [mm]), ``wing_mass`` (one wing's mass
  [g]) and ``frequency`` (f [Hz]) for a multi-objective problem (docs/multi_objective.md);
  lift >= m g and Re <= Re_max stay constraints;
* ``constants``: the physical constants (docs/model.md §1 defaults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

from wingbo.constants import DEFAULT_CONSTANTS, PhysicalConstants
from wingbo.errors import ConfigError, DesignError

__all__ = ["HoverSpec", "SPACES", "SCHEMES", "DTYPES", "OBJECTIVES"]

#: the hover problem's objectives: name -> record column (its units in the name)
OBJECTIVES: dict[str, str] = {"power": "p_star_w_per_g", "tip_radius": "tip_radius_mm", "wing_mass": "wing_mass_g",
                              "frequency": "f_hz"}

SPACES = ("table1", "scaling-law")
SCHEMES = ("gauss", "midpoint")
DTYPES = ("float64", "float32")

#: the keys every stored identity has (runs written before HoverSpec stored exactly these)
_CORE_KEYS = ("mass_g", "re_max", "space", "sigma", "scheme", "n_span", "n_time", "dtype")


def _number(name: str, value: Any, *, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    if not positive and value < 0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")
    return float(value)


def _count(name: str, value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name} must be a positive integer (or left out), got {value!r}")
    return int(value)


@dataclass(frozen=True)
class HoverSpec:
    """The hover problem's settings (see the module docstring); validated, frozen."""

    mass_g: float = 30.0
    re_max: float = 13000.0
    space: str = "table1"
    sigma: float = 0.2
    bounds: tuple[tuple[str, float, float], ...] = ()
    scheme: str = "gauss"
    n_span: int | None = None
    n_time: int | None = None
    n_fine: int | None = None
    dtype: str = "float64"
    device: str = "cpu"
    compile: bool = False
    penalty_lift: float = 1000.0
    penalty_re: float = 1000.0
    reparametrise_re: bool = False
    flat_wing: bool = False
    objectives: tuple[str, ...] = ("power",)
    constants: PhysicalConstants = field(default_factory=lambda: DEFAULT_CONSTANTS)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 - frozen dataclass
        for name in ("mass_g", "re_max", "sigma"):
            set_(name, _number(name, getattr(self, name)))
        for name in ("penalty_lift", "penalty_re"):
            set_(name, _number(name, getattr(self, name), positive=False))
        if self.space not in SPACES:
            raise ConfigError(f"space must be one of {', '.join(SPACES)}, got {self.space!r}")
        if self.scheme not in SCHEMES:
            raise ConfigError(f"scheme must be one of {', '.join(SCHEMES)}, got {self.scheme!r}")
        for name in ("n_span", "n_time", "n_fine"):
            set_(name, _count(name, getattr(self, name)))
        if self.dtype not in DTYPES:
            raise ConfigError(f"dtype must be one of {', '.join(DTYPES)}, got {self.dtype!r}")
        if not isinstance(self.device, str) or not self.device:
            raise ConfigError(f"device must be a device name such as 'cpu' or 'cuda', got {self.device!r}")
        if not isinstance(self.compile, bool):
            raise ConfigError(f"compile must be true or false, got {self.compile!r}")
        if not isinstance(self.reparametrise_re, bool):
            raise ConfigError(f"reparametrise_re must be true or false, got {self.reparametrise_re!r}")
        if not isinstance(self.flat_wing, bool):
            raise ConfigError(f"flat_wing must be true or false, got {self.flat_wing!r}")
        set_("objectives", _objectives(self.objectives))
        if isinstance(self.constants, Mapping):
            try:
                set_("constants", PhysicalConstants(**self.constants))
            except TypeError as exc:
                raise ConfigError(f"constants: {exc}") from None
        if not isinstance(self.constants, PhysicalConstants):
            raise ConfigError(f"constants must be a PhysicalConstants or a table, got {self.constants!r}")
        set_("bounds", _normalised_bounds(self.bounds))
        self.resolution()  # the quadrature's own checks (e.g. an odd n_time)
        self.parameter_space()  # the box's corners must be physically meaningful

    # ------------------------------------------------------------------ what it builds
    def resolution(self):
        """The ``wingbo.physics.Resolution`` of these settings."""
        from wingbo.physics import Resolution

        default = Resolution.reference() if self.scheme == "midpoint" else Resolution()
        try:
            return Resolution(n_span=default.n_span if self.n_span is None else self.n_span,
                              n_time=default.n_time if self.n_time is None else self.n_time,
                              scheme=self.scheme, n_fine=default.n_fine if self.n_fine is None else self.n_fine)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def parameter_space(self):
        """The optimisation box (``wingbo.space.ParameterSpace``, display units)."""
        from wingbo.space import TABLE1_SPACE, ParameterSpace

        try:
            base = TABLE1_SPACE if self.space == "table1" else ParameterSpace.from_body_mass(self.mass_g, self.sigma)
            space = base.with_bounds(**{k: (lo, hi) for k, lo, hi in self.bounds}) if self.bounds else base
            space.validate_physical(space.bounds())
        except DesignError as exc:
            msg = str(exc).replace("row 0:", "lower bound", 1).replace("row 1:", "upper bound", 1)
            raise ConfigError(f"bounds: {msg}") from None
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        return space

    def build(self, device: str | None = None):
        """The ``HoverProblem`` (on ``device``, default ``self.device``)."""
        from wingbo.problems.hover import HoverProblem

        return HoverProblem(self if device is None else replace(self, device=device))

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON/TOML values (``bounds`` as lists, ``constants`` as a table)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "bounds":
                v = [list(b) for b in v]
            elif f.name == "objectives":
                v = list(v)
            elif f.name == "constants":
                v = {k.name: getattr(v, k.name) for k in fields(v)}
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], source: str = "problem") -> "HoverSpec":
        """The spec of a dict (``to_dict``'s, a TOML table, a stored identity); unknown keys are
        refused. Errors name ``source``."""
        if not isinstance(doc, Mapping):
            raise ConfigError(f"{source} must be a table, got {type(doc).__name__}")
        allowed = [f.name for f in fields(cls)]
        unknown = sorted(set(doc) - set(allowed))
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {allowed}")
        kw = dict(doc)
        if "bounds" in kw:
            b = kw["bounds"]
            if isinstance(b, Mapping):  # {column: [lo, hi]} (the stored form of a box)
                b = [(k, *v) for k, v in b.items()]
            kw["bounds"] = tuple(tuple(x) for x in b)
        try:
            return cls(**kw)
        except ConfigError as exc:
            raise ConfigError(f"{source}.{exc}" if str(exc).split(" ", 1)[0] in allowed else f"{source}: {exc}") \
                from None
        except TypeError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    def to_toml(self, table: str | None = None) -> str:
        """TOML text of ``to_dict()`` (under ``[table]`` when given); ``None`` values are left out."""
        from wingbo._util.toml import dumps

        doc = {k: v for k, v in self.to_dict().items() if v is not None and k != "constants"}
        if self.constants != DEFAULT_CONSTANTS:
            doc["constants"] = self.to_dict()["constants"]
        return dumps({table: doc} if table else doc)

    def identity(self) -> dict[str, Any]:
        """The settings that determine the problem's values (JSON values, no device): a resumed
        run or dataset must match them. The eight core keys always; the others only where they
        differ from their defaults, so that identities stored before they existed still match."""
        full, default = self.to_dict(), HoverSpec().to_dict()
        out = {k: full[k] for k in _CORE_KEYS}
        for k, v in full.items():
            if k not in _CORE_KEYS and k != "device" and v != default[k]:
                out[k] = v
        return out

    @property
    def is_default(self) -> bool:
        """The paper's problem at the default resolution (the one ``wingbo/data/reference_optimum.json``
        is for); the device and ``compile`` do not matter, nor ``sigma`` on the Table 1 box."""
        ignore = {"device", "compile"} | ({"sigma"} if self.space == "table1" else set())
        a, b = self.to_dict(), HoverSpec().to_dict()
        return all(a[k] == b[k] for k in a if k not in ignore)


def _objectives(value: Any) -> tuple[str, ...]:
    """The objectives as a tuple of names (a comma-separated string and record columns such as
    ``tip_radius_mm`` are accepted); ``ConfigError`` for unknown or repeated names, or for one
    objective other than ``power``."""
    names = tuple(v.strip() for v in value.split(",")) if isinstance(value, str) else value
    if isinstance(names, (list, tuple)):  # a record column names its objective too
        by_column = {c: k for k, c in OBJECTIVES.items()}
        names = tuple(by_column.get(n, n) if isinstance(n, str) else n for n in names)
    if not isinstance(names, tuple) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"objectives must be a list of names from {', '.join(OBJECTIVES)}, got {value!r}")
    unknown = [n for n in names if n not in OBJECTIVES]
    if unknown:
        raise ConfigError(f"objectives: unknown {', '.join(map(repr, unknown))}; choose from {', '.join(OBJECTIVES)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"objectives: each at most once, got {', '.join(names)}")
    if len(names) == 1 and names != ("power",):
        raise ConfigError(f"objectives: one objective must be power (P*); {names[0]} alone needs a second one")
    return names


def _normalised_bounds(items: Any) -> tuple[tuple[str, float, float], ...]:
    """Bounds overrides as ``((name, lower, upper), ...)`` in design-vector order, by parameter name."""
    from wingbo.space import TABLE1_SPACE

    names, columns = TABLE1_SPACE.names, TABLE1_SPACE.columns
    seen: dict[str, tuple[float, float]] = {}
    for item in items or ():
        if isinstance(item, (str, bytes)) or len(item) != 3:
            raise ConfigError(f"bounds entries are (name, lower, upper), got {item!r}")
        name, lo, hi = item
        if name in columns:
            name = names[columns.index(name)]
        if name not in names:
            raise ConfigError(f"bounds: unknown parameter {item[0]!r}; known: {', '.join(names)} "
                              f"(or the columns {', '.join(columns)})")
        try:
            lo, hi = float(lo), float(hi)
        except (TypeError, ValueError):
            raise ConfigError(f"bounds for {name}: lower and upper must be numbers, got {item[1]!r}, {item[2]!r}") \
                from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"bounds for {name}: need finite lower < upper, got [{lo}, {hi}]")
        if name in seen:
            raise ConfigError(f"bounds for {name} given twice")
        seen[name] = (lo, hi)
    return tuple((k, *seen[k]) for k in names if k in seen)

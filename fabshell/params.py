"""Parameters and tolerances: one frozen, documented, validated place.

Units are in the names.  Every value is checked once, at the entry point,
with a message that names the key, the value and what is allowed; the
config file (``fabshell run --config design.toml``) and the command line
map onto the same fields.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields

from .elements import BevelMode
from .errors import InputError


@dataclass(frozen=True)
class Tolerances:
    """What every result must meet (SPEC section 7); ``None`` turns a tolerance off.

    ``congruence_mm``: largest distance between corresponding solid vertices
    of an element and its mold after the best rigid fit.  ``planar_mm``:
    largest diagonal distance of a face.  ``surface_m``: largest distance of a
    vertex to the design surface (boundary vertices: to their boundary curve).
    ``facing_rad``: half the largest angle between contacting side faces.
    ``volume_spread``: the paper's similarity error (dimensionless).
    """

    congruence_mm: float | None = 1.0
    planar_mm: float | None = 0.5
    surface_m: float | None = 0.05
    facing_rad: float | None = 0.035
    volume_spread: float | None = 0.005

    @classmethod
    def paper(cls) -> Tolerances:
        """The paper's own criteria: only volume spread, facing and surface deviation."""
        return cls(congruence_mm=None, planar_mm=None)


# (default, low, high, unit, help) for every run parameter; the template of
# `fabshell init` and the validation share this table.
PARAMETERS: dict[str, tuple] = {
    "fairing": (
        True,
        None,
        None,
        "",
        "when planar faces tilt over 0.35 rad from the design surface, fair the form-found "
        "shell and planarize again (false: keep the shell as form-found)",
    ),
    "tol_form_kept": (
        0.25,
        0.0,
        10.0,
        "",
        "form kept by the planar shell: its largest vertex move from the form-found shell, "
        "and the rise it loses, each at most this fraction of the form-found rise",
    ),
    "allow_below_ground": (
        False,
        None,
        None,
        "",
        "let planarization put vertices below the ground the supports stand on (false: such "
        "a shell is refused)",
    ),
    "thickness_m": (0.10, 1e-3, 2.0, "m", "element thickness tau"),
    "bevel_mode": ("mold", None, None, "", "mold (one bevel per cluster edge slot), prism, exact"),
    "tol_congruence_mm": (1.0, 1e-3, 1000.0, "mm", "congruence of every solid vertex to its mold"),
    "tol_planar_mm": (0.5, 1e-3, 100.0, "mm", "planarity (diagonal distance) of every face"),
    "tol_surface_m": (0.05, 1e-4, 10.0, "m", "distance of every vertex to the design surface"),
    "tol_facing_rad": (0.035, 1e-4, 1.0, "rad", "half the angle between contacting side faces"),
    "tol_volume_spread": (
        0.005,
        1e-6,
        1.0,
        "",
        "the paper's similarity error (V_max - V_mean) / V_mean",
    ),
    "criteria": (
        "fabshell",
        None,
        None,
        "",
        "fabshell (every tolerance) or paper (volume spread, facing, surface only)",
    ),
    "seed": (0, 0, 2**31 - 1, "", "seed of the clustering (which face seeds first)"),
    "allow_flip": (
        False,
        None,
        None,
        "",
        "let mirror-image faces share a mold (prism elements only)",
    ),
    "w_similarity": (1.0, 0.0, 1e6, "", "omega_s, weight of F_s"),
    "w_approximation": (0.5, 0.0, 1e6, "", "omega_a, weight of F_a"),
    "w_facing": (1.0, 0.0, 1e6, "", "omega_f, weight of F_f"),
    "density_kg_m3": (2400.0, 1.0, 50000.0, "kg/m3", "material density for the bill of materials"),
    "max_seconds": (120.0, 1.0, 1e6, "s", "time budget of the k search"),
    "max_attempts": (
        0,
        0,
        10**9,
        "",
        "attempt budget of the k search: it stops after reading this many optimized merge "
        "attempts, a budget that does not depend on the machine's speed (0: no limit; "
        "max_seconds still applies)",
    ),
    "workers": (
        0,
        0,
        64,
        "",
        "processes trying merges side by side in the k search (0: one per core, at most 8)",
    ),
    "search_paths": (
        1,
        1,
        64,
        "",
        "paths of the k search: after the first, each merges again from the orbits in a "
        "perturbed order while the budget lasts; the smallest k is kept",
    ),
    "guarded_merges": (
        False,
        None,
        None,
        "",
        "optimize single merges with the guarded least squares (steep rows beyond the "
        "surface, planarity and facing targets; its best point within the tolerances when the "
        "last one misses them); "
        "with several paths, every second path takes the other one",
    ),
}


@dataclass(frozen=True)
class RunParameters:
    """Everything ``fabshell run`` takes besides the input shell (see :data:`PARAMETERS`)."""

    fairing: bool = True
    tol_form_kept: float = 0.25
    allow_below_ground: bool = False
    thickness_m: float = 0.10
    bevel_mode: BevelMode = BevelMode.MOLD
    tol_congruence_mm: float = 1.0
    tol_planar_mm: float = 0.5
    tol_surface_m: float = 0.05
    tol_facing_rad: float = 0.035
    tol_volume_spread: float = 0.005
    criteria: str = "fabshell"
    seed: int = 0
    allow_flip: bool = False
    w_similarity: float = 1.0
    w_approximation: float = 0.5
    w_facing: float = 1.0
    density_kg_m3: float = 2400.0
    max_seconds: float = 120.0
    max_attempts: int = 0
    workers: int = 0
    search_paths: int = 1
    guarded_merges: bool = False

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            default, lo, hi, unit, _ = PARAMETERS[f.name]
            if f.name == "bevel_mode":
                try:
                    object.__setattr__(self, "bevel_mode", BevelMode(value))
                except ValueError:
                    raise InputError(
                        f"bevel_mode = {value!r} is not allowed; use one of: mold, prism, exact"
                    ) from None
                continue
            if f.name == "criteria":
                if value not in ("fabshell", "paper"):
                    raise InputError(f"criteria = {value!r} is not allowed; use fabshell or paper")
                continue
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise InputError(f"{f.name} = {value!r} must be true or false")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(
                    f"{f.name} = {value!r} must be a number ({unit or 'dimensionless'})"
                )
            if isinstance(default, int) and not isinstance(default, bool) and int(value) != value:
                raise InputError(f"{f.name} = {value!r} must be an integer")
            if not (lo <= value <= hi) or value != value:
                raise InputError(
                    f"{f.name} = {value!r} is out of range; allowed {lo:g} to {hi:g}"
                    + (f" {unit}" if unit else "")
                )
        if self.allow_flip and self.bevel_mode is not BevelMode.PRISM:
            raise InputError(
                "allow_flip = true needs bevel_mode = prism: a flipped element with bevels is not "
                "congruent to its mold"
            )

    @property
    def search_workers(self) -> int:
        """The number of processes the k search uses (``workers``, 0 = one per core, <= 8)."""
        if self.workers:
            return int(self.workers)
        affinity = getattr(os, "sched_getaffinity", None)
        cores = len(affinity(0)) if affinity else (os.cpu_count() or 1)
        return max(1, min(8, cores))

    @property
    def tolerances(self) -> Tolerances:
        if self.criteria == "paper":
            return Tolerances(
                congruence_mm=None,
                planar_mm=None,
                surface_m=self.tol_surface_m,
                facing_rad=self.tol_facing_rad,
                volume_spread=self.tol_volume_spread,
            )
        return Tolerances(
            self.tol_congruence_mm,
            self.tol_planar_mm,
            self.tol_surface_m,
            self.tol_facing_rad,
            self.tol_volume_spread,
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["bevel_mode"] = self.bevel_mode.value
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "parameters") -> RunParameters:
        unknown = sorted(set(d) - set(PARAMETERS))
        if unknown:
            raise InputError(
                f"{source}: unknown key {unknown[0]!r}; allowed keys: {', '.join(PARAMETERS)}"
            )
        try:
            return cls(**d)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None

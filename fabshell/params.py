"""Parameters and tolerances: one frozen, documented, validated place.

Units are in the names.  Every value is checked once, at the entry point,
with a message that names the key, the value and what is allowed; the
config file (``fabshell run --config design.toml``) and the command line
map onto the same fields.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields
from enum import Enum
from typing import NamedTuple

from .errors import InputError


class BevelMode(str, Enum):
    """How side faces are tilted (SPEC section 7)."""

    PRISM = "prism"  #: all bevels 0 (paper eq. 15 as written)
    MOLD = "mold"  #: one bevel per cluster edge slot, shared by every member (default)
    EXACT = "exact"  #: each side face on the bisector of its contact


class Parameter(NamedTuple):
    """One run parameter, written once: its default, allowed range (``low`` to
    ``high``; None: not a number), unit and meaning, and its command-line option
    (``flag``; ``choices`` and ``metavar`` for argparse).  :class:`RunParameters`'
    defaults, the options of ``fabshell run``, the template of ``fabshell init``
    and docs/parameters.md are all derived from :data:`PARAMETERS`."""

    default: object
    low: float | None
    high: float | None
    unit: str
    help: str
    flag: str | None = None
    choices: tuple[str, ...] | None = None
    metavar: str | None = None
    allowed: str | None = None  # what is allowed, where low, high and choices cannot say it


# Every run parameter (see :class:`Parameter`).
PARAMETERS: dict[str, Parameter] = {
    "fairing": Parameter(
        True,
        None,
        None,
        "",
        "when planar faces tilt over 0.35 rad from the design surface, fair the form-found "
        "shell and planarize again (false: keep the shell as form-found)",
        "--no-fairing",
    ),
    "tol_form_kept": Parameter(
        0.25,
        0.0,
        10.0,
        "",
        "form kept by the planar shell: its largest vertex move from the form-found shell, "
        "and the rise it loses, each at most this fraction of the form-found rise",
        "--tol-form-kept",
        metavar="FRACTION",
    ),
    "allow_below_ground": Parameter(
        False,
        None,
        None,
        "",
        "let planarization put vertices below the ground the supports stand on (false: such "
        "a shell is refused)",
        "--allow-below-ground",
    ),
    "thickness_m": Parameter(
        0.10, 1e-3, 2.0, "m", "element thickness tau", "--thickness", metavar="M"
    ),
    "joint_mm": Parameter(
        0.0,
        0.0,
        100.0,
        "mm",
        "nominal joint between neighbouring side faces: each mold edge is set back by half of "
        "it, and more where the side faces are not parallel, so that no joint is negative "
        "(0, the default: a dry joint with shims, the elements touching where they are closest; "
        "5: a pad joint; 10-20: mortar)",
        "--joint-mm",
    ),
    "bevel_mode": Parameter(
        "mold",
        None,
        None,
        "",
        "mold (one bevel per cluster edge slot), prism, exact",
        "--bevel",
        choices=("mold", "prism", "exact"),
    ),
    "tol_congruence_mm": Parameter(
        1.0,
        1e-3,
        1000.0,
        "mm",
        "congruence of every solid vertex to its mold",
        "--tol-congruence-mm",
    ),
    "tol_planar_mm": Parameter(
        0.5,
        1e-3,
        100.0,
        "mm",
        "planarity (diagonal distance) of every face",
        "--tol-planar-mm",
    ),
    "tol_surface_m": Parameter(
        0.05,
        1e-4,
        10.0,
        "m",
        "distance of every vertex to the design surface",
        "--tol-surface-m",
    ),
    "tol_facing_rad": Parameter(
        0.035,
        1e-4,
        1.0,
        "rad",
        "half the angle between contacting side faces",
        "--tol-facing-rad",
    ),
    "tol_volume_spread": Parameter(
        0.005,
        1e-6,
        1.0,
        "",
        "the paper's similarity error (V_max - V_mean) / V_mean",
        "--tol-volume-spread",
    ),
    "tol_overlap_um": Parameter(
        1.0,
        0.0,
        1e4,
        "um",
        "interpenetration of neighbouring elements: the most any joint may be negative",
        "--tol-overlap-um",
    ),
    "tol_joint_open_mm": Parameter(
        10.0,
        0.0,
        1000.0,
        "mm",
        "the widest any joint may open beyond joint_mm",
        "--tol-joint-open-mm",
    ),
    "tol_bearing": Parameter(
        0.5,
        0.0,
        1.0,
        "",
        "the smallest fraction of a side face that must face its neighbour",
        "--tol-bearing",
    ),
    "criteria": Parameter(
        "fabshell",
        None,
        None,
        "",
        "fabshell (every tolerance) or paper (volume spread, facing, surface only)",
        "--criteria",
        choices=("fabshell", "paper"),
    ),
    "seed": Parameter(
        0, 0, 2**31 - 1, "", "seed of the clustering (which face seeds first)", "--seed"
    ),
    "allow_flip": Parameter(
        False,
        None,
        None,
        "",
        "let mirror-image faces share a mold (prism elements only)",
        "--allow-flip",
    ),
    "w_similarity": Parameter(1.0, 0.0, 1e6, "", "omega_s, weight of F_s"),
    "w_approximation": Parameter(0.5, 0.0, 1e6, "", "omega_a, weight of F_a"),
    "w_facing": Parameter(1.0, 0.0, 1e6, "", "omega_f, weight of F_f"),
    "density_kg_m3": Parameter(
        2400.0,
        1.0,
        50000.0,
        "kg/m3",
        "material density for the bill of materials",
        "--density",
        metavar="KG_M3",
    ),
    "site_north_deg": Parameter(
        0.0,
        -360.0,
        360.0,
        "deg",
        "where north points on the plan, degrees counterclockwise from the plan's +y axis "
        "(0: +y is north and +x east); the setting-out coordinates and the marking plan's "
        "north arrow follow it",
        "--site-north",
        metavar="DEG",
    ),
    "site_origin_e_m": Parameter(
        0.0,
        -1e7,
        1e7,
        "m",
        "site easting of the plan's origin (x = y = z = 0) in the setting-out coordinates",
        "--site-e",
        metavar="M",
    ),
    "site_origin_n_m": Parameter(
        0.0,
        -1e7,
        1e7,
        "m",
        "site northing of the plan's origin in the setting-out coordinates",
        "--site-n",
        metavar="M",
    ),
    "site_origin_h_m": Parameter(
        0.0,
        -1e5,
        1e5,
        "m",
        "site level of the plan's origin (the ground the supports stand on, z = 0) in the "
        "setting-out coordinates",
        "--site-h",
        metavar="M",
    ),
    "max_seconds": Parameter(120.0, 1.0, 1e6, "s", "time budget of the k search", "--max-seconds"),
    "max_attempts": Parameter(
        0,
        0,
        10**9,
        "",
        "attempt budget of the k search: it stops after reading this many optimized merge "
        "attempts, a budget that does not depend on the machine's speed (0: no limit; "
        "max_seconds still applies)",
        "--max-attempts",
        metavar="N",
    ),
    "workers": Parameter(
        0,
        0,
        64,
        "",
        "processes trying merges side by side in the k search, and writing and inspecting "
        "a package's files (0: one per core, at most 8)",
        "--workers",
    ),
    "search_paths": Parameter(
        1,
        1,
        64,
        "",
        "paths of the k search: after the first, each merges again from the orbits in a "
        "perturbed order while the budget lasts; the smallest k is kept",
        "--paths",
        metavar="N",
    ),
    "scheduler": Parameter(
        "",
        None,
        None,
        "",
        "where the k search's attempts run: empty, this machine's worker processes; "
        "'local', a Dask cluster started on this machine with `workers` processes; or a "
        "Dask scheduler's address, tcp://HOST:PORT, whose workers have fabshell installed "
        "(docs/search.md); the answer is the same on each",
        "--scheduler",
        metavar="ADDRESS",
        allowed="'', local or tcp://HOST:PORT",
    ),
    "guarded_merges": Parameter(
        False,
        None,
        None,
        "",
        "optimize single merges with the guarded least squares (steep rows beyond the "
        "surface, planarity and facing targets; its best point within the tolerances when the "
        "last one misses them); "
        "with several paths, every second path takes the other one",
        "--guarded",
    ),
    "local_merges": Parameter(
        False,
        None,
        None,
        "",
        "optimize each merge over the region it touches (the merged sets' faces and the "
        "faces next to them; every other vertex held), its result measured on the whole "
        "shell; once every local attempt of a final pass has failed, its merges are tried "
        "over the whole shell (docs/search.md)",
        "--local-merges",
    ),
}


def check_value(name: str, value, par: Parameter) -> None:
    """Raise :class:`InputError`, naming ``name``, unless ``value`` is allowed by
    ``par``: one of its choices, true or false where its default is, else a number
    within ``low`` to ``high`` (a whole number where the default is one)."""
    default, lo, hi, unit = par[:4]
    if isinstance(default, str) and par.choices is None:
        if not isinstance(value, str):
            raise InputError(f"{name} = {value!r} must be a text ({par.allowed})")
        if name == "scheduler" and value not in ("", "local") and "://" not in value:
            raise InputError(
                f"scheduler = {value!r} is not a scheduler's address; use '' (this machine's "
                "worker processes), local (a Dask cluster on this machine) or tcp://HOST:PORT"
            )
        return
    if par.choices is not None:
        if value not in par.choices:
            raise InputError(
                f"{name} = {value!r} is not allowed; use one of: {', '.join(par.choices)}"
            )
        return
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{name} = {value!r} must be true or false")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name} = {value!r} must be a number ({unit or 'dimensionless'})")
    if isinstance(default, int) and int(value) != value:
        raise InputError(f"{name} = {value!r} must be an integer")
    if not (lo <= value <= hi) or value != value:
        raise InputError(
            f"{name} = {value!r} is out of range; allowed {lo:g} to {hi:g}"
            + (f" {unit}" if unit else "")
        )


@dataclass(frozen=True)
class Tolerances:
    """What every result must meet (SPEC section 7); ``None`` turns a tolerance off.

    ``congruence_mm``: largest distance between corresponding solid vertices
    of an element and its mold after the best rigid fit.  ``planar_mm``:
    largest diagonal distance of a face.  ``surface_m``: largest distance of a
    vertex to the design surface (boundary vertices: to their boundary curve).
    ``facing_rad``: half the largest angle between contacting side faces.
    ``volume_spread``: the paper's similarity error (dimensionless).
    ``joint_open_mm``: the widest any joint may open beyond the nominal joint
    (after the setbacks that close negative gaps); ``bearing_min``: the
    smallest fraction of a contact side face that faces its neighbour.
    """

    congruence_mm: float | None = PARAMETERS["tol_congruence_mm"].default
    planar_mm: float | None = PARAMETERS["tol_planar_mm"].default
    surface_m: float | None = PARAMETERS["tol_surface_m"].default
    facing_rad: float | None = PARAMETERS["tol_facing_rad"].default
    volume_spread: float | None = PARAMETERS["tol_volume_spread"].default
    joint_open_mm: float | None = PARAMETERS["tol_joint_open_mm"].default
    bearing_min: float | None = PARAMETERS["tol_bearing"].default

    @classmethod
    def paper(cls) -> Tolerances:
        """The paper's own criteria: only volume spread, facing and surface deviation."""
        return cls(congruence_mm=None, planar_mm=None, joint_open_mm=None, bearing_min=None)


def processes(workers: int, most: int = 8) -> int:
    """The processes a ``workers`` setting asks for: itself, or 0 for one per core
    of those this process may run on (at most ``most``)."""
    if workers:
        return int(workers)
    affinity = getattr(os, "sched_getaffinity", None)
    cores = len(affinity(0)) if affinity else (os.cpu_count() or 1)
    return max(1, min(most, cores))


def manifest_processes(manifest: dict) -> int:
    """The processes a package's run used (its manifest's ``parameters.workers``):
    what writing and inspecting its files use."""
    return processes(manifest.get("parameters", {}).get("workers", 1))


@dataclass(frozen=True)
class RunParameters:
    """Everything ``fabshell run`` takes besides the input shell (see :data:`PARAMETERS`)."""

    fairing: bool = PARAMETERS["fairing"].default
    tol_form_kept: float = PARAMETERS["tol_form_kept"].default
    allow_below_ground: bool = PARAMETERS["allow_below_ground"].default
    thickness_m: float = PARAMETERS["thickness_m"].default
    joint_mm: float = PARAMETERS["joint_mm"].default
    bevel_mode: BevelMode = BevelMode(PARAMETERS["bevel_mode"].default)
    tol_congruence_mm: float = PARAMETERS["tol_congruence_mm"].default
    tol_planar_mm: float = PARAMETERS["tol_planar_mm"].default
    tol_surface_m: float = PARAMETERS["tol_surface_m"].default
    tol_facing_rad: float = PARAMETERS["tol_facing_rad"].default
    tol_volume_spread: float = PARAMETERS["tol_volume_spread"].default
    tol_overlap_um: float = PARAMETERS["tol_overlap_um"].default
    tol_joint_open_mm: float = PARAMETERS["tol_joint_open_mm"].default
    tol_bearing: float = PARAMETERS["tol_bearing"].default
    criteria: str = PARAMETERS["criteria"].default
    seed: int = PARAMETERS["seed"].default
    allow_flip: bool = PARAMETERS["allow_flip"].default
    w_similarity: float = PARAMETERS["w_similarity"].default
    w_approximation: float = PARAMETERS["w_approximation"].default
    w_facing: float = PARAMETERS["w_facing"].default
    density_kg_m3: float = PARAMETERS["density_kg_m3"].default
    site_north_deg: float = PARAMETERS["site_north_deg"].default
    site_origin_e_m: float = PARAMETERS["site_origin_e_m"].default
    site_origin_n_m: float = PARAMETERS["site_origin_n_m"].default
    site_origin_h_m: float = PARAMETERS["site_origin_h_m"].default
    max_seconds: float = PARAMETERS["max_seconds"].default
    max_attempts: int = PARAMETERS["max_attempts"].default
    workers: int = PARAMETERS["workers"].default
    search_paths: int = PARAMETERS["search_paths"].default
    guarded_merges: bool = PARAMETERS["guarded_merges"].default
    local_merges: bool = PARAMETERS["local_merges"].default
    scheduler: str = PARAMETERS["scheduler"].default

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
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
            check_value(f.name, value, PARAMETERS[f.name])
        if self.allow_flip and self.bevel_mode is not BevelMode.PRISM:
            raise InputError(
                "allow_flip = true needs bevel_mode = prism: a flipped element with bevels is not "
                "congruent to its mold"
            )

    @property
    def search_workers(self) -> int:
        """The number of processes the k search uses (``workers``, 0 = one per core, <= 8)."""
        return processes(self.workers)

    @property
    def tolerances(self) -> Tolerances:
        if self.criteria == "paper":
            return Tolerances(
                congruence_mm=None,
                planar_mm=None,
                surface_m=self.tol_surface_m,
                facing_rad=self.tol_facing_rad,
                volume_spread=self.tol_volume_spread,
                joint_open_mm=None,
                bearing_min=None,
            )
        return Tolerances(
            self.tol_congruence_mm,
            self.tol_planar_mm,
            self.tol_surface_m,
            self.tol_facing_rad,
            self.tol_volume_spread,
            self.tol_joint_open_mm,
            self.tol_bearing,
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

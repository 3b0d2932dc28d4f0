"""grainbreak from Python: micro-CT sand grains segmented, measured, crushed and fitted.

numpy in, numpy out. Volumes are (z, y, x) arrays in C order; the voxel size travels next to
them as ``spacing_m``, in metres (one number, or (z, y, x)). Inside, every quantity is SI
(m, m^2, m^3, N, Pa); column names carry their unit (``d_eq_m``, ``peak_force_n``,
``sigma_f_pa``).

Keyword options are the command line's, spelled with underscores: ``median_size=5`` is
``grainbreak segment --median-size 5``, ``no_fill_holes=True`` is ``--no-fill-holes``; the
defaults and checks are the same code. ``help(grainbreak.segment)`` lists them.

Long calls (segment, measure, crush, study) release the GIL, take ``progress=callable``
(called as ``progress(stage, fraction_or_None)``) and stop on Ctrl-C (KeyboardInterrupt) at
the next progress point. Results depend only on the inputs and seeds, not on ``threads``.

Errors are :class:`GrainbreakError` (subclasses :class:`InvalidInput`,
:class:`InvalidParameter`) with the command line's messages; arrays of a wrong dtype or rank
raise ``TypeError`` / ``ValueError``.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._native import GrainbreakError, InvalidInput, InvalidParameter

__version__ = _native.__version__

__all__ = [
    "GrainbreakError",
    "InvalidInput",
    "InvalidParameter",
    "Table",
    "CrushResult",
    "read_volume",
    "write_volume",
    "read_mesh",
    "phantom",
    "segment",
    "score",
    "measure",
    "fractal",
    "mesh",
    "crush",
    "weibull",
    "fit",
    "study",
]

Spacing = Union[float, Sequence[float]]
Progress = Optional[Callable[[str, Optional[float]], Any]]


class Table(dict):
    """Columns of a table: column name -> numpy array, in the order of the CLI's CSV.

    ``pandas.DataFrame(table)`` works; :meth:`to_pandas` does it for you.
    """

    def to_pandas(self):
        """The table as a ``pandas.DataFrame`` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("to_pandas() needs pandas: pip install pandas") from e
        return pd.DataFrame(dict(self))

    def __len__(self) -> int:  # number of rows, as a DataFrame's
        for v in self.values():
            return len(v)
        return 0

    @property
    def columns(self) -> List[str]:
        return list(self.keys())


@dataclass
class CrushResult:
    """One grain's numerical crushing test.

    summary: the CLI's summary.json (peak_force_n, sigma_f_pa, d_platen_m, d_eq_m, n_fragments,
        n_primary_fragments, quasi_static, ..., SI units).
    curve: force-displacement rows (force_displacement.csv columns).
    breaks: bond breaks (bond_breaks.csv columns).
    fragments, fragments_loose: fragments.csv / fragments_loose.csv columns.
    fragment_meshes: the closed surface of each fragment of ``fragments``, as
        (vertices (n, 3) in metres, faces (m, 3)).
    """

    summary: Dict[str, Any]
    curve: Table
    breaks: Table
    fragments: Table
    fragments_loose: Table
    fragment_meshes: List[Tuple[np.ndarray, np.ndarray]] = field(repr=False)

    @property
    def peak_force_n(self) -> float:
        return self.summary["peak_force_n"]

    @property
    def sigma_f_pa(self) -> float:
        return self.summary["sigma_f_pa"]


def _doc(name: str, text: str) -> str:
    try:
        opts = _native.options_help(name)
    except Exception:  # pragma: no cover - documentation only
        opts = ""
    if not opts:
        return text
    body = "\n".join("    " + line if line else "" for line in opts.splitlines())
    return text.rstrip() + "\n\nKeyword options (the command line's, defaults as there):\n\n" + body + "\n"


def read_volume(path: Union[str, os.PathLike], **options) -> Tuple[np.ndarray, Tuple[float, float, float]]:
    """Read a volume: TIFF (stack or slice folder), NRRD, NIfTI or raw.

    Returns (array (z, y, x), spacing (z, y, x) in metres). A file without a voxel size gets
    1 m per voxel and a ``UserWarning``; pass ``voxel_size="20um"`` to set it.
    """
    arr, spacing, source = _native.read_volume(os.fspath(path), **options)
    if source == "missing":
        warnings.warn(
            f"{path} carries no voxel size; using 1 m per voxel. Pass voxel_size='20um' "
            "(for example) for physical results.",
            UserWarning,
            stacklevel=2,
        )
    return arr, spacing


def write_volume(path: Union[str, os.PathLike], array: np.ndarray, spacing_m: Spacing) -> None:
    """Write ``array`` with its voxel size (metres) to TIFF/NRRD/NIfTI/raw by extension.

    The file is written to a temporary name and renamed, so a crash never leaves a
    half-written file. dtypes: uint8, uint16, uint32, float32 (bool as uint8, int16 as float32).
    """
    _native.write_volume(os.fspath(path), array, spacing_m)


def read_mesh(path: Union[str, os.PathLike], mesh_unit: str = "1m") -> Tuple[np.ndarray, np.ndarray]:
    """Read a closed triangle mesh (STL, PLY, OBJ) as (vertices (n, 3) in metres, faces (m, 3)).

    STL carries no unit: ``mesh_unit`` is the length of one file unit ("1mm", "1um", "1m").
    """
    return _native.read_mesh(os.fspath(path), mesh_unit)


def phantom(**options) -> Dict[str, Any]:
    """Synthetic micro-CT sand with exact ground truth (``grainbreak phantom`` in memory).

    Returns a dict: ``grey`` (uint16), ``labels`` (uint32 truth), ``spacing_m``, ``grains``
    (a :class:`Table` of each grain's exact geometry) and ``summary``.
    """
    d = _native.phantom(**options)
    d["grains"] = Table(d["grains"])
    return d


def segment(grey: np.ndarray, spacing_m: Spacing, *, return_summary: bool = False,
            progress: Progress = None, threads: Optional[int] = None, **options):
    """Classical 3D grain segmentation of a grey volume: denoise, threshold, distance map,
    markers, watershed (``grainbreak segment``; the same labels for the same options).

    grey: (z, y, x) array, uint8/uint16/uint32/float32 (int16 and bool accepted).
    spacing_m: voxel size in metres.
    Returns the labels (uint32, 0 = pore), or (labels, summary dict) with return_summary.
    """
    labels, summary = _native.segment(grey, spacing_m, progress=progress, threads=threads, **options)
    return (labels, summary) if return_summary else labels


def score(pred: np.ndarray, gt: np.ndarray, **options) -> Dict[str, Any]:
    """Compare labels with a ground truth (``grainbreak score``): ARI, mean IoU, fraction of
    grains with IoU > 0.5 / 0.9, SA50, mSA, F1, VI split/merge, split and merged counts,
    foreground accuracy, grain counts."""
    return _native.score(pred, gt, **options)


def measure(labels: np.ndarray, spacing_m: Spacing, *, grey: Optional[np.ndarray] = None,
            return_meshes: bool = False, progress: Progress = None,
            threads: Optional[int] = None, **options):
    """Size, shape and fractal dimension of every grain (``grainbreak measure``).

    Returns a :class:`Table` with the columns of the CLI's CSV (label, n_voxels, volume_m3,
    area_m2, d_eq_m = (6V/pi)^(1/3), a_m >= b_m >= c_m, ei = b/a, fi = c/b,
    si = (36 pi V^2)^(1/3)/A, convexity, fd (3D box counting), ...), or (table, meshes) with
    return_meshes, meshes mapping label -> (vertices, faces) in metres. With ``grey``, the
    mean_grey and std_grey columns are filled.
    """
    table, meshes = _native.measure(labels, spacing_m, grey=grey, return_meshes=return_meshes,
                                    progress=progress, threads=threads, **options)
    table = Table(table)
    return (table, meshes) if return_meshes else table


def fractal(volume: np.ndarray, spacing_m: Optional[Spacing] = None, **options):
    """3D box-counting dimension (``grainbreak fractal``): of a binary array (one dict: fd, r2,
    sizes_vox, counts, ...), or of every label of a label array (a list of dicts)."""
    return _native.fractal(volume, spacing_m, **options)


def mesh(labels: np.ndarray, label: int, spacing_m: Spacing, smooth: float = 0.75) -> Tuple[np.ndarray, np.ndarray]:
    """The surface of one grain by marching cubes after Gaussian smoothing of ``smooth``
    voxels (spam's 0.75 by default, as ``measure``): (vertices (n, 3) in metres, faces (m, 3))."""
    return _native.mesh(labels, int(label), spacing_m, float(smooth))


def crush(vertices: np.ndarray, faces: np.ndarray, *, progress: Progress = None, **options) -> CrushResult:
    """Numerical single-particle crushing test of one grain (``grainbreak crush``): Voronoi
    blocks cut to the grain, parallel bonds, two platens (paper Table 1 by default).

    vertices: (n, 3) in metres (or ``mesh_unit``), faces: (m, 3) vertex indices; a closed mesh.
    Options: the CLI's (``blocks``, ``seed``, ``section``, ``scale_to_d="1.5mm"``,
    ``mesh_unit``, ``threads``, ``config`` = a TOML file) and every crusher parameter under
    its study.toml ``[crush]`` name (``bond_radius_multiplier=0.5``, ``platen_velocity_m_s=0.04``, ...).
    """
    d = _native.crush(vertices, faces, progress=progress, **options)
    return CrushResult(
        summary=d["summary"],
        curve=Table(d["curve"]),
        breaks=Table(d["breaks"]),
        fragments=Table(d["fragments"]),
        fragments_loose=Table(d["fragments_loose"]),
        fragment_meshes=list(d["fragment_meshes"]),
    )


def weibull(strengths, **options) -> Dict[str, Any]:
    """Two-parameter Weibull fit P_s = exp(-(sigma/sigma0)^m) (``grainbreak weibull``): m,
    sigma0 (in the strengths' unit) and their intervals, and the plotted points under ``ps``.
    """
    return _native.weibull(np.asarray(strengths, dtype=np.float64), **options)


def fit(x, y, model: str = "all") -> Dict[str, Any]:
    """Regression y = f(x) (``grainbreak fit``): model linear, exp, exp-loglin, exp-offset,
    power, or all (a dict by model name). Each fit: a, b (c), se, R^2 (r2), MSE (mse)."""
    return _native.fit(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), model)


def study(config: Union[str, os.PathLike, Dict[str, Any], None], out: Union[str, os.PathLike], *,
          resume: bool = False, quiet: bool = True, threads: Optional[int] = None,
          progress: Progress = None) -> Dict[str, Any]:
    """A whole study (``grainbreak study``): segmentation, measurement, crushing, fragments,
    statistics, figures and report into ``out``.

    config: a study.toml path, a dict of its sections ({"select": {"max_grains": 3}, ...}),
    or None for the defaults (the built-in phantom). Ctrl-C stops at the next grain or stage;
    ``resume=True`` then keeps the grains already crushed.
    """
    if isinstance(config, (str, os.PathLike)):
        config = os.fspath(config)
    return _native.study(config, os.fspath(out), resume=resume, quiet=quiet, threads=threads,
                         progress=progress)


segment.__doc__ = _doc("segment", segment.__doc__ or "")
measure.__doc__ = _doc("measure", measure.__doc__ or "")
fractal.__doc__ = _doc("fractal", fractal.__doc__ or "")
crush.__doc__ = _doc("crush", crush.__doc__ or "")
weibull.__doc__ = _doc("weibull", weibull.__doc__ or "")
phantom.__doc__ = _doc("phantom", phantom.__doc__ or "")
score.__doc__ = _doc("score", score.__doc__ or "")
read_volume.__doc__ = _doc("read_volume", read_volume.__doc__ or "")

"""The scenario dataset: one Parquet file, documented and versioned schema, validating loader.

Layout (schema version 1): one row per episode step, sorted by (episode, t_s), static scenario
columns repeated on each row of their episode. Column order and types are ``COLUMNS``.

==============  =======  ===================================================================
column          type     meaning
==============  =======  ===================================================================
episode         int32    episode id, 0..E-1
t_s             float64  time since the episode start, s (steps of ``dt_s``)
period          int8     PeriodOfDay code (0 morning, 1 afternoon, 2 night), static
cloud           int8     CloudCover code (0 none, 1 low, 2 moderate, 3 high), static
start_cte_m     float32  scenario start cross-track error, m, static
start_he_deg    float32  scenario start heading error, deg, static
cte_est_m       float32  learned component's cte estimate, m (> 0 left)
he_est_deg      float32  learned component's he estimate, deg (> 0 nose left)
cte_act_m       float32  actual cte, m
he_act_deg      float32  actual he, deg
y_cte_m         float32  safety metric |cte_act| - 5 m (>= 0 is a violation)
y_he_deg        float32  safety metric |he_act| - 5 deg
lat_deg         float64  WGS84 latitude of the aircraft reference point
lon_deg         float64  WGS84 longitude
heading_deg     float32  true heading, deg clockwise from north
speed_mps       float32  ground speed, m/s
==============  =======  ===================================================================

File metadata key ``companion.dataset`` holds JSON: ``schema_version``, ``dt_s``, ``seed``,
``runway`` and ``generator`` (free-form provenance), and ``case`` when it is not ``act``.

Case ``ads`` (the lane-keeping car of the study's second case study, sim/ads/): one row per
step, the same ordering rules, columns ``ADS_COLUMNS``:

==============  =======  ===================================================================
episode         int32    episode id, 0..E-1
t_s             float64  time since the episode start, s
run             int32    the one-lap run the episode was cut from
weather         int8     Weather code (0 clear, 1 fog, 2 rain, 3 snow), static
intensity_pct   float32  weather intensity, %, static
start_cte_m     float32  cte at the episode's first step, m, static
sa_est_deg      float32  learned component's steering-angle estimate, deg (> 0 left)
sa_ideal_deg    float32  the ideal lane keeper's steering angle, deg (ground truth)
cte_act_m       float32  actual cte to the lane centerline, m (> 0 left)
he_act_deg      float32  actual heading error, deg (> 0 nose left)
y_cte_m         float32  safety metric |cte_act| - 5 m
along_m         float32  position along the circuit, m
curvature_1pm   float32  road curvature there, 1/m (> 0 turning left)
lat_deg         float64  WGS84 latitude
lon_deg         float64  WGS84 longitude
heading_deg     float32  true heading, deg clockwise from north
speed_mps       float32  ground speed, m/s
==============  =======  ===================================================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from models.errors import DatasetError

SCHEMA_VERSION = 1
METADATA_KEY = b"companion.dataset"
CTE_THRESHOLD_M = 5.0
HE_THRESHOLD_DEG = 5.0

COLUMNS: tuple[tuple[str, str], ...] = (
    ("episode", "int32"),
    ("t_s", "float64"),
    ("period", "int8"),
    ("cloud", "int8"),
    ("start_cte_m", "float32"),
    ("start_he_deg", "float32"),
    ("cte_est_m", "float32"),
    ("he_est_deg", "float32"),
    ("cte_act_m", "float32"),
    ("he_act_deg", "float32"),
    ("y_cte_m", "float32"),
    ("y_he_deg", "float32"),
    ("lat_deg", "float64"),
    ("lon_deg", "float64"),
    ("heading_deg", "float32"),
    ("speed_mps", "float32"),
)
COLUMN_NAMES = tuple(name for name, _ in COLUMNS)
STATIC_COLUMNS = ("period", "cloud", "start_cte_m", "start_he_deg")

ADS_COLUMNS: tuple[tuple[str, str], ...] = (
    ("episode", "int32"),
    ("t_s", "float64"),
    ("run", "int32"),
    ("weather", "int8"),
    ("intensity_pct", "float32"),
    ("start_cte_m", "float32"),
    ("sa_est_deg", "float32"),
    ("sa_ideal_deg", "float32"),
    ("cte_act_m", "float32"),
    ("he_act_deg", "float32"),
    ("y_cte_m", "float32"),
    ("along_m", "float32"),
    ("curvature_1pm", "float32"),
    ("lat_deg", "float64"),
    ("lon_deg", "float64"),
    ("heading_deg", "float32"),
    ("speed_mps", "float32"),
)
ADS_STATIC_COLUMNS = ("weather", "intensity_pct", "start_cte_m")

# case -> (columns, static columns, {categorical column: allowed codes})
CASES: dict[str, tuple[tuple[tuple[str, str], ...], tuple[str, ...], dict[str, tuple]]] = {
    "act": (COLUMNS, STATIC_COLUMNS, {"period": (0, 1, 2), "cloud": (0, 1, 2, 3)}),
    "ads": (ADS_COLUMNS, ADS_STATIC_COLUMNS, {"weather": (0, 1, 2, 3)}),
}


@dataclass(frozen=True)
class Dataset:
    """A whole dataset in memory: ``columns[name]`` is a 1-D array over all steps.

    ``offsets`` has E+1 entries; episode i spans rows ``offsets[i]:offsets[i+1]``.
    """

    columns: dict[str, np.ndarray]
    dt_s: float
    seed: int | None = None
    runway: str = ""
    generator: dict = field(default_factory=dict)
    case: str = "act"  # "act" (the taxiing aircraft) or "ads" (the lane-keeping car)

    def __post_init__(self) -> None:
        validate_columns(self.columns, self.case)

    @property
    def offsets(self) -> np.ndarray:
        ep = self.columns["episode"]
        starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
        return np.r_[starts, len(ep)].astype(np.int64)

    @property
    def n_episodes(self) -> int:
        return len(self.offsets) - 1

    def episode(self, i: int) -> dict[str, np.ndarray]:
        """Columns of episode i (views, not copies)."""
        off = self.offsets
        return {k: v[off[i] : off[i + 1]] for k, v in self.columns.items()}

    def static(self) -> dict[str, np.ndarray]:
        """Per-episode static columns, shape (E,) each."""
        first = self.offsets[:-1]
        return {k: self.columns[k][first] for k in CASES[self.case][1]}

    @property
    def static_columns(self) -> tuple[str, ...]:
        return CASES[self.case][1]


def validate_columns(columns: dict[str, np.ndarray], case: str = "act") -> None:
    """Raise DatasetError naming the first problem: missing/extra column, dtype, order, NaN."""
    if case not in CASES:
        raise DatasetError(f"dataset case {case!r}: expected one of {sorted(CASES)}")
    schema, _, codes = CASES[case]
    names = tuple(n for n, _ in schema)
    missing = [c for c in names if c not in columns]
    if missing:
        raise DatasetError(
            f"dataset is missing column(s) {missing}; expected schema v{SCHEMA_VERSION} "
            f"({case}) columns {list(names)}"
        )
    extra = [c for c in columns if c not in names]
    if extra:
        raise DatasetError(f"dataset has unexpected column(s) {extra}")
    n = len(columns["episode"])
    if n == 0:
        raise DatasetError("dataset has no rows")
    for name, dtype in schema:
        arr = columns[name]
        if arr.ndim != 1 or len(arr) != n:
            raise DatasetError(f"column {name!r}: expected 1-D length {n}, found shape {arr.shape}")
        if arr.dtype != np.dtype(dtype):
            raise DatasetError(f"column {name!r}: expected dtype {dtype}, found {arr.dtype}")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise DatasetError(f"column {name!r}: non-finite value at row {bad}")
    ep = columns["episode"]
    if np.any(np.diff(ep) < 0):
        raise DatasetError("column 'episode': rows are not sorted by episode")
    t = columns["t_s"]
    same = ep[1:] == ep[:-1]
    if np.any(np.diff(t)[same] <= 0):
        raise DatasetError("column 't_s': time does not increase within an episode")
    for name, allowed in codes.items():
        if not np.all(np.isin(columns[name], allowed)):
            raise DatasetError(f"column {name!r}: expected codes {allowed[0]}..{allowed[-1]}")


def save_dataset(ds: Dataset, path: str | Path) -> None:
    """Write ``ds`` to ``path`` (Parquet, zstd). Deterministic: same data, same bytes."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = {
        "schema_version": SCHEMA_VERSION,
        "dt_s": ds.dt_s,
        "seed": ds.seed,
        "runway": ds.runway,
        "generator": ds.generator,
    }
    if ds.case != "act":  # act files stay byte-identical to those written before cases
        meta["case"] = ds.case
    names = [n for n, _ in CASES[ds.case][0]]
    table = pa.table({name: pa.array(ds.columns[name]) for name in names})
    table = table.replace_schema_metadata({METADATA_KEY: json.dumps(meta, sort_keys=True).encode()})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp, compression="zstd", write_statistics=False)
    tmp.replace(path)


def load_dataset(path: str | Path) -> Dataset:
    """Read and validate a dataset file; DatasetError with a one-line reason otherwise."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset file not found: {path}")
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise DatasetError(
            f"{path}: not a readable Parquet dataset ({str(exc).splitlines()[0]})"
        ) from None
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise DatasetError(
            f"{path}: not a companion dataset (no '{METADATA_KEY.decode()}' metadata)"
        )
    try:
        meta = json.loads(raw)
    except ValueError:
        raise DatasetError(f"{path}: dataset metadata is not valid JSON") from None
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{path}: dataset schema version {version}, this program reads version {SCHEMA_VERSION}"
        )
    columns = {name: table.column(name).to_numpy() for name in table.column_names}
    try:
        return Dataset(
            columns,
            float(meta["dt_s"]),
            meta.get("seed"),
            meta.get("runway", ""),
            meta.get("generator", {}),
            meta.get("case", "act"),
        )
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None

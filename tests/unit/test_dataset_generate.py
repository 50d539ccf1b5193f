"""Dataset generation: schema, determinism across worker counts, recorded quantities."""

import hashlib

import numpy as np
import pytest
from rounding import U32

from models.dataset import COLUMN_NAMES, load_dataset, save_dataset
from sim.errors import SimError
from sim.generate import generate_dataset
from sim.world import WorldConfig

SHORT = WorldConfig(taxi_distance_m=60.0)  # ~12 s episodes: fast tests


def _metric_of(y: np.ndarray, x: np.ndarray) -> bool:
    """y = |x| - 5, both stored float32 from float64: x and y each rounded once (u32 |x|,
    u32 |y|), and the check's own float32 subtraction once more (u32 |y|)."""
    err = np.abs(y.astype(np.float64) - (np.abs(x.astype(np.float64)) - 5.0))
    return bool(np.all(err <= U32 * (np.abs(x) + 2 * np.abs(y))))


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_same_seed_gives_byte_identical_file_for_any_worker_count(tmp_path):
    paths = []
    for workers in (1, 2, 3):
        ds = generate_dataset(
            7, seed=5, workers=workers, config=SHORT, progress=False, chunk_size=3
        )
        p = tmp_path / f"w{workers}.parquet"
        save_dataset(ds, p)
        paths.append(p)
    assert len({_digest(p) for p in paths}) == 1
    other = tmp_path / "seed6.parquet"
    save_dataset(generate_dataset(7, 6, 1, SHORT, False, 3), other)
    assert _digest(other) != _digest(paths[0])


def test_chunking_does_not_change_the_data():
    a = generate_dataset(5, 2, 1, SHORT, False, chunk_size=5)
    b = generate_dataset(5, 2, 1, SHORT, False, chunk_size=2)
    for name in COLUMN_NAMES:
        assert np.array_equal(a.columns[name], b.columns[name]), name


def test_generated_dataset_follows_schema_and_metric_definitions(tmp_path):
    ds = generate_dataset(4, 0, 1, SHORT, False)
    p = tmp_path / "d.parquet"
    save_dataset(ds, p)
    back = load_dataset(p)
    c = back.columns
    assert back.n_episodes == 4 and back.dt_s == 1.0 and back.seed == 0
    for y, x in (("y_cte_m", "cte_act_m"), ("y_he_deg", "he_act_deg")):
        assert _metric_of(c[y], c[x]), y
    for i in range(4):
        ep = back.episode(i)
        assert ep["t_s"][0] == 0.0 and np.all(np.diff(ep["t_s"]) == 1.0)
        assert len(set(ep["period"].tolist())) == 1
    assert np.all((c["speed_mps"] > 2.5) & (c["speed_mps"] < 6.0))


def test_invalid_generation_arguments_raise_sim_error():
    with pytest.raises(SimError, match="--scenarios"):
        generate_dataset(0, 0, 1, SHORT, False)
    with pytest.raises(SimError, match="--workers"):
        generate_dataset(2, 0, 0, SHORT, False)

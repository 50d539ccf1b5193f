"""The dataset loader names what is wrong with a bad file."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from models.dataset import load_dataset, save_dataset
from models.errors import DatasetError
from sim.generate import generate_dataset
from sim.world import WorldConfig


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    p = tmp_path_factory.mktemp("ds") / "good.parquet"
    save_dataset(generate_dataset(3, 0, 1, WorldConfig(taxi_distance_m=40.0), False), p)
    return p


def test_round_trip_preserves_columns(good):
    ds = load_dataset(good)
    again = good.with_name("again.parquet")
    save_dataset(ds, again)
    assert again.read_bytes() == good.read_bytes()


def test_truncated_file_is_rejected_with_a_clear_message(good, tmp_path):
    cut = tmp_path / "cut.parquet"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="not a readable Parquet dataset"):
        load_dataset(cut)


def test_foreign_parquet_file_is_rejected(tmp_path):
    p = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"x": np.arange(3)}), p)
    with pytest.raises(DatasetError, match="not a companion dataset"):
        load_dataset(p)


def test_missing_file_and_non_parquet_are_rejected(tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "nope.parquet")
    txt = tmp_path / "text.parquet"
    txt.write_text("hello")
    with pytest.raises(DatasetError, match="not a readable Parquet"):
        load_dataset(txt)


def test_wrong_column_type_is_named(good, tmp_path):
    t = pq.read_table(good)
    i = t.schema.get_field_index("cte_act_m")
    t2 = t.set_column(i, "cte_act_m", t.column("cte_act_m").cast(pa.float64()))
    p = tmp_path / "typed.parquet"
    pq.write_table(t2.replace_schema_metadata(t.schema.metadata), p)
    with pytest.raises(DatasetError, match="'cte_act_m'.*float32"):
        load_dataset(p)

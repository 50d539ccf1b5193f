"""Per-series 70/10/20 time split without look-ahead; normalisation from the train part only."""

import dataclasses

import numpy as np
import pytest
from rounding import U32, U64

from models.api import FeatureSchema, toward_edge
from models.errors import ModelError
from models.synthetic import make_dataset
from models.windowing import Normalizer, Part, fingerprint, make_windows, split_bounds

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics


def test_split_bounds_are_70_10_20():
    assert split_bounds(100) == (70, 80)
    assert split_bounds(200) == (140, 160)


def test_windows_respect_their_part_and_never_look_ahead():
    ds = make_dataset(3, 50, seed=1)
    schema = FeatureSchema.for_target("cte")
    k, h = 9, 3
    a, b = split_bounds(50)
    tr = make_windows(ds, schema, k, h, Part.TRAIN)
    va = make_windows(ds, schema, k, h, Part.VAL)
    te = make_windows(ds, schema, k, h, Part.TEST)
    assert tr.origin.max() + h < a  # every train target inside the train part
    assert va.origin.min() + 1 >= a and va.origin.max() + h < b
    assert te.origin.min() + 1 >= b and te.origin.max() + h <= 49
    # rolling windows: stride 1 on the test part, every target step of the part is covered
    per_ep = te.origin[te.episode == 0]
    assert np.all(np.diff(per_ep) == 1)
    assert per_ep.min() + 1 == b and per_ep.max() + h == 49
    # values: context ends at the origin, targets follow it
    ep0 = ds.episode(0)
    i = 0
    t = int(te.origin[i])
    assert np.array_equal(te.y_past[i], ep0["y_cte_m"][t - k + 1 : t + 1])
    assert np.array_equal(te.y_future[i], ep0["y_cte_m"][t + 1 : t + 1 + h])
    assert te.past_real.shape == (len(te), k, 2)


def _mean_tol(v: np.ndarray) -> float:
    """Two float64 means of the same n values, summed in different orders: each within
    n u64 * mean|v| of the exact mean (and a std, from the sum of squares, within the same
    relative amount of its own size: std >= |deviation| sums bound it alike)."""
    return len(v) * U64 * float(np.mean(np.abs(v))) + U64


def test_normalizer_uses_train_part_only():
    ds = make_dataset(2, 40, seed=2)
    schema = FeatureSchema.for_target("he")
    norm = Normalizer.fit(ds, schema)
    a, _ = split_bounds(40)
    y = np.concatenate([ds.episode(i)["y_he_deg"][:a] for i in range(2)]).astype(np.float64)
    assert abs(norm.y_mean - y.mean()) <= _mean_tol(y)
    assert abs(norm.y_std - y.std()) <= _mean_tol(y - y.mean())
    assert Normalizer.from_dict(norm.to_dict()) == norm


def test_fingerprint_changes_with_the_data():
    ds1, ds2 = make_dataset(2, 30, seed=1), make_dataset(2, 30, seed=2)
    assert fingerprint(ds1) == fingerprint(make_dataset(2, 30, seed=1))
    assert fingerprint(ds1) != fingerprint(ds2)


def test_toward_edge_is_positive_toward_the_nearer_edge():
    """Rule: he_out = he * sign(cte): left of the centerline (cte > 0) nose left (he > 0) closes
    on the left edge; right of it (cte < 0) nose right (he < 0) closes on the right edge."""
    assert toward_edge(2.0, 3.0) == 2.0  # (he, cte)
    assert toward_edge(-2.0, -3.0) == 2.0
    assert toward_edge(-2.0, 3.0) == -2.0
    assert toward_edge(2.0, -3.0) == -2.0
    assert toward_edge(2.0, 0.0) == 0.0


def test_derived_input_is_computed_from_the_fused_columns():
    """Rule: a schema input that is no dataset column but a derived one (he_out_deg) is
    computed from its source columns, for the windows and the normaliser alike."""
    ds = make_dataset(3, 50, seed=4)
    schema = dataclasses.replace(
        FeatureSchema.for_target("cte"), past_real=("cte_est_m", "he_out_deg", "cte_est_out_m")
    )
    te = make_windows(ds, schema, 9, 3, Part.TEST)
    ep0 = ds.episode(0)
    t = int(te.origin[0])
    want = ep0["he_act_deg"] * np.sign(ep0["cte_act_m"])
    # a float32 column times a sign, stored as float32: at most one rounding, u32 relative
    assert np.allclose(te.past_real[0, :, 1], want[t - 8 : t + 1], rtol=U32, atol=0)
    assert np.array_equal(te.past_real[0, :, 0], ep0["cte_est_m"][t - 8 : t + 1])
    est_out = ep0["cte_est_m"] * np.sign(ep0["cte_act_m"])
    assert np.allclose(te.past_real[0, :, 2], est_out[t - 8 : t + 1], rtol=U32, atol=0)
    norm = Normalizer.fit(ds, schema)
    a, _ = split_bounds(50)
    tr = np.concatenate(
        [(ds.episode(i)["he_act_deg"] * np.sign(ds.episode(i)["cte_act_m"]))[:a] for i in range(3)]
    )
    tr = tr.astype(np.float64)
    assert abs(norm.past_mean[1] - tr.mean()) <= _mean_tol(tr)


def test_heading_oriented_inputs_are_signed_by_the_fused_heading():
    """Rule: the he model's ``*_hdg_*`` inputs are value * sign(fused he) row by row."""
    ds = make_dataset(2, 50, seed=5)
    names = ("he_est_hdg_deg", "cte_est_hdg_m", "cte_hdg_m")
    schema = dataclasses.replace(FeatureSchema.for_target("he"), past_real=names)
    te = make_windows(ds, schema, 6, 2, Part.TEST)
    ep0 = ds.episode(0)
    t = int(te.origin[0])
    s = np.sign(ep0["he_act_deg"])
    for j, col in enumerate(("he_est_deg", "cte_est_m", "cte_act_m")):
        assert np.allclose(te.past_real[0, :, j], (ep0[col] * s)[t - 5 : t + 1]), col


def test_unknown_input_names_the_missing_column():
    ds = make_dataset(2, 30, seed=1)
    schema = dataclasses.replace(FeatureSchema.for_target("cte"), past_real=("no_such_m",))
    with pytest.raises(ModelError, match="no_such_m"):
        make_windows(ds, schema, 9, 3, Part.TEST)

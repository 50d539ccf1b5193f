"""Artifacts (format version 2, .npz, torch-free): round trip, single-window path, corrupt /
foreign / mismatched / old-format files, the version-1 converter."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from f32_bound import assert_float32_close, forecaster_float64_and_sigma

import models
from cli.main import main
from models import artifact
from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window
from models.artifact import dims_for, load, save
from models.config import PRESETS
from models.errors import ArtifactError
from models.inference import NumpyForecaster
from models.registry import build_module
from models.runtime import TorchForecaster
from models.synthetic import make_dataset
from models.windowing import Normalizer, Part, make_windows

torch.set_num_threads(1)
KINDS = ("tft", "mqcnn", "seq2seq", "deepar")
DS = make_dataset(4, 40, seed=3)


def _forecaster(kind: str, target: str = "cte") -> TorchForecaster:
    torch.manual_seed(0)
    schema = FeatureSchema.for_target(target)
    spec = ForecastSpec(kind, target, 3, 3, 1.0, QUANTILES, schema)
    params = PRESETS[kind]["tiny"]
    module = build_module(kind, dims_for(spec), params)
    return TorchForecaster(module, spec, Normalizer.fit(DS, schema), params=params, n_samples=400)


def _batch(schema):
    return make_windows(DS, schema, 9, 3, Part.TEST).batch(slice(0, 6))


@pytest.mark.parametrize("kind", KINDS)
def test_save_load_round_trip_keeps_weights_metadata_and_outputs(kind, tmp_path):
    fc = _forecaster(kind)
    path = save(fc, tmp_path / f"{kind}.npz", extra={"trained_by": {"who": "test"}})
    back = load(path, n_samples=400)
    assert isinstance(back, NumpyForecaster)
    assert back.spec == fc.spec and back.normalizer == fc.normalizer and back.params == fc.params
    assert back.meta["trained_by"] == {"who": "test"}
    assert back.meta["weights_sha256"] == artifact.weights_digest(fc.state)
    for name, value in fc.state.items():
        assert np.array_equal(back.state[name], value) and back.state[name].dtype == value.dtype
    # the same weights through the same NumPy code: the same outputs, bit for bit
    same = NumpyForecaster(fc.state, fc.spec, fc.normalizer, fc.params, n_samples=400)
    batch = _batch(fc.spec.schema)
    assert np.array_equal(back.predict_batch(batch), same.predict_batch(batch))
    # and a NumpyForecaster saves as it loaded
    again = load(save(back, tmp_path / "again.npz"), n_samples=400)
    assert again.meta["weights_sha256"] == back.meta["weights_sha256"]


def test_deepar_noise_is_seeded_and_reseed_repeats_it(tmp_path):
    back = load(save(_forecaster("deepar"), tmp_path / "d.npz"), n_samples=400, seed=7)
    batch = _batch(back.spec.schema)
    first, second = back.predict_batch(batch), back.predict_batch(batch)
    assert not np.array_equal(first, second)  # fresh noise each call
    back.reseed()
    assert np.array_equal(back.predict_batch(batch), first)
    other = load(save(_forecaster("deepar"), tmp_path / "e.npz"), n_samples=400, seed=7)
    assert np.array_equal(other.predict_batch(batch), first)  # same seed, same forecasts


@pytest.mark.parametrize("kind", ("tft", "mqcnn"))
def test_single_window_predict_is_within_rounding_of_the_batch_row(kind, tmp_path):
    """The single-window path (np.dot, cached static contexts) and the batched one round
    differently; each within LAMBDA sigma of the float64 function (tests/unit/f32_bound.py)."""
    tfc = _forecaster(kind)
    fc = load(save(tfc, tmp_path / "m.npz"))
    batch = _batch(fc.spec.schema)
    _, sigma = forecaster_float64_and_sigma(tfc.module, tfc.normalizer, batch)
    rows = fc.predict_batch(batch)
    for i in (0, 3, 3, 5):  # repeated row: exercises the static-context cache
        w = Window(*(np.asarray(f[i]) for f in batch))
        assert_float32_close(fc.predict(w), rows[i], sigma[i], f"row {i}", implementations=2)


def test_truncated_or_foreign_file_is_rejected_with_one_line(tmp_path):
    path = save(_forecaster("seq2seq"), tmp_path / "m.npz")
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ArtifactError, match="not a readable model file") as exc:
        load(path)
    assert "\n" not in str(exc.value)
    (tmp_path / "junk.npz").write_bytes(b"hello")
    with pytest.raises(ArtifactError, match="not a readable model file"):
        load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ArtifactError, match="not a companion model file"):
        load(tmp_path / "other.npz")


def test_a_changed_weight_fails_the_checksum_and_a_flipped_byte_the_zip_crc(tmp_path):
    path = save(_forecaster("mqcnn"), tmp_path / "m.npz")
    meta, state = artifact.read(path)
    name = sorted(state)[0]
    state[name] = state[name].copy()
    state[name].reshape(-1)[0] += 1.0
    artifact.write(path, meta, state)  # the old digest kept
    with pytest.raises(ArtifactError, match="checksum"):
        load(path)
    path = save(_forecaster("mqcnn"), tmp_path / "n.npz")
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 3] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError) as exc:
        load(path)
    assert "\n" not in str(exc.value)


def test_other_format_version_is_rejected(tmp_path):
    path = save(_forecaster("mqcnn"), tmp_path / "m.npz")
    meta, state = artifact.read(path)
    header = {"format": artifact.FORMAT, "format_version": 99, "meta": meta}
    arrays = {artifact.WEIGHTS + k: v for k, v in state.items()}
    np.savez(path, __companion__=np.frombuffer(json.dumps(header).encode(), np.uint8), **arrays)
    with pytest.raises(ArtifactError, match="format version 99"):
        load(path)


@pytest.mark.parametrize("change", ["missing", "extra", "shape"])
def test_weights_that_do_not_fit_the_kind_are_rejected(change, tmp_path):
    """Loading is strict without torch: every weight of the kind present, none extra, the
    model forecasts with them (a wrong shape fails there)."""
    path = save(_forecaster("tft"), tmp_path / "m.npz")
    meta, state = artifact.read(path)
    if change == "missing":
        del state["head.bias"]
    elif change == "extra":
        state["head.extra"] = np.zeros(3, np.float32)
    else:
        state["head.weight"] = np.zeros((5, 3), np.float32)
    meta["weights_sha256"] = artifact.weights_digest(state)
    artifact.write(path, meta, state)
    with pytest.raises(ArtifactError, match="do not fit a tft model") as exc:
        load(path)
    assert "\n" not in str(exc.value)


def _legacy_file(fc: TorchForecaster, path):
    """A format-version-1 artifact as the torch-based save wrote it."""
    state = fc.state
    meta = artifact._meta_for(fc, state, None)
    blob = {
        "format": artifact.FORMAT,
        "format_version": 1,
        "meta": meta,
        "state_dict": {k: torch.from_numpy(v) for k, v in state.items()},
    }
    torch.save(blob, path)
    return path


def test_a_version_1_torch_file_is_refused_with_the_convert_command(tmp_path):
    old = _legacy_file(_forecaster("mqcnn"), tmp_path / "old.pt")
    with pytest.raises(ArtifactError, match=r"format version 1.*companion model convert") as exc:
        load(old)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("kind", ("tft", "deepar"))
def test_convert_keeps_weights_digest_and_outputs(kind, tmp_path, capsys):
    fc = _forecaster(kind)
    old = _legacy_file(fc, tmp_path / "old.pt")
    assert main(["model", "convert", str(old), str(tmp_path / "new.npz")]) == 0
    assert "format version 2" in capsys.readouterr().out
    new = load(tmp_path / "new.npz", n_samples=400)
    assert new.meta["converted_from"] == {"format_version": 1, "file": "old.pt"}
    assert new.meta["weights_sha256"] == artifact.weights_digest(fc.state)
    same = NumpyForecaster(fc.state, fc.spec, fc.normalizer, fc.params, n_samples=400)
    batch = _batch(fc.spec.schema)
    assert np.array_equal(new.predict_batch(batch), same.predict_batch(batch))
    assert main(["model", "info", str(tmp_path / "new.npz")]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == kind


def test_convert_of_a_bad_file_is_one_line_and_status_2(tmp_path, capsys):
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    assert main(["model", "convert", str(tmp_path / "junk.pt"), str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "not a readable model file" in err and err.count("\n") == 1
    assert not (tmp_path / "x.npz").exists()


def test_schema_mismatch_names_the_field(tmp_path):
    path = save(_forecaster("tft", "cte"), tmp_path / "m.npz")
    live = dataclasses.replace(FeatureSchema.for_target("cte"), past_real=("cte_est_m",))
    with pytest.raises(ArtifactError, match="past_real"):
        load(path, schema=live)
    with pytest.raises(ArtifactError, match="target"):
        load(path, schema=FeatureSchema.for_target("he"))
    assert load(path, schema=FeatureSchema.for_target("cte")).spec.target == "cte"


def test_missing_file_and_bad_default_name(tmp_path):
    with pytest.raises(ArtifactError, match="not found"):
        models.load(tmp_path / "nope.npz")
    with pytest.raises(ArtifactError, match="default:cte or default:he"):
        models.load("default:speed")

"""The monitor loads the model files its config names and refuses, at start-up and in one line,
a model whose inputs the live monitor cannot produce."""

import dataclasses

import pytest
import torch

from companion.app import load_forecasters
from companion.config import load_config
from companion.decisions import Requirement
from models.api import QUANTILES, FeatureSchema, ForecastSpec
from models.artifact import dims_for, save
from models.config import PRESETS
from models.errors import ArtifactError
from models.registry import build_module
from models.runtime import TorchForecaster
from models.synthetic import make_dataset
from models.windowing import Normalizer

torch.set_num_threads(1)


def _model_file(tmp_path, past_real):
    schema = dataclasses.replace(FeatureSchema.for_target("cte"), past_real=past_real)
    spec = ForecastSpec("seq2seq", "cte", 3, 3, 1.0, QUANTILES, schema)
    params = PRESETS["seq2seq"]["tiny"]
    torch.manual_seed(0)
    module = build_module("seq2seq", dims_for(spec), params)
    # statistics from real columns (the refused input's stand-in is the estimator's he)
    fit_on = tuple("he_est_deg" if n == "no_such_m" else n for n in past_real)
    norm = Normalizer.fit(
        make_dataset(2, 40, seed=1), dataclasses.replace(schema, past_real=fit_on)
    )
    path = save(TorchForecaster(module, spec, norm, params=params), tmp_path / "m.npz")
    cfg = tmp_path / "monitor.yaml"
    cfg.write_text(
        f"version: 1\nrequirements: {{cte: {{model: {path}}}, he: {{enabled: false}}}}\n"
    )
    return load_config(cfg)


def test_a_model_using_the_outward_heading_input_is_served(tmp_path):
    """Rule: any past input the live history produces (he_out_deg included) is accepted."""
    cfg = _model_file(tmp_path, ("cte_est_m", "he_est_deg", "he_out_deg"))
    fc, names = load_forecasters(cfg)
    assert fc[Requirement.CTE].spec.schema.past_real[-1] == "he_out_deg"
    assert "seq2seq" in names["cte"]


def test_a_model_needing_an_input_the_monitor_lacks_is_refused_at_start_up(tmp_path):
    """Rule: a model input the live monitor cannot produce stops start-up with its name."""
    cfg = _model_file(tmp_path, ("cte_est_m", "no_such_m"))
    with pytest.raises(ArtifactError, match=r"cannot serve cte .*no_such_m") as err:
        load_forecasters(cfg)
    assert "\n" not in str(err.value)

"""The monitor for the lane-keeping ADS: the steering-angle estimator on the wire, the config,
the schema rules, and the in-process closed loop on the circuit (HOLD before the departure)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from companion.ads_config import ads_config
from companion.config import load_config
from companion.decisions import Requirement
from companion.scenario import Weather
from companion.slots import check_spec
from companion.testing_forecaster import TrendForecaster
from mavlink_io._mav import encode, mavlink, new_codec
from mavlink_io.decode import Decoder, EstimatorMapping, EstimatorTransport
from mavlink_io.errors import MavlinkIOError
from models.api import FeatureSchema

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _nvf(tb: int, name: bytes, value: float):
    raw = encode(new_codec(1, 191), mavlink.MAVLink_named_value_float_message(tb, name, value))
    (msg,) = new_codec(0, 0).parse_buffer(raw)
    return msg


def test_configs_ads_yaml_is_the_built_in_ads_config():
    assert dataclasses.replace(load_config(CONFIGS / "ads.yaml"), source="") == dataclasses.replace(
        ads_config(), source=""
    )


def test_steering_estimator_one_named_value_is_one_output_in_radians():
    d = Decoder(EstimatorMapping(steer_name="ADS_SA"))
    (out,) = d.decode(_nvf(100, b"ADS_SA", -6.0), 7)
    assert out.t_ns == 7 and out.steer_rad == pytest.approx(math.radians(-6.0))
    assert math.isnan(out.cte_m) and math.isnan(out.he_rad)
    assert d.decode(_nvf(100, b"ACT_CTE", 1.0), 8) == ()  # not this estimator's name
    assert d.decode(_nvf(100, b"ADS_SA", -6.0), 9) == ()  # a duplicate, dropped
    assert d.decode(_nvf(90, b"ADS_SA", 1.0), 10) == ()  # stamped before the last one
    (nan,) = d.decode(_nvf(200, b"ADS_SA", float("nan")), 11)
    assert math.isnan(nan.steer_rad)
    st = d.stats
    assert (st.estimator_duplicates, st.estimator_out_of_order, st.estimator_nan) == (1, 1, 1)


def test_a_steering_estimator_needs_named_value_float_and_a_wire_sized_name():
    with pytest.raises(MavlinkIOError, match="steer_name"):
        EstimatorMapping(steer_name="STEERING_ANGLE")
    with pytest.raises(MavlinkIOError, match="NAMED_VALUE_FLOAT"):
        EstimatorMapping(steer_name="ADS_SA", transport=EstimatorTransport.DEBUG_VECT)


def test_model_inputs_must_come_from_the_configured_kind_of_estimator():
    """Rule: a model never reads an estimator output the live estimator does not produce."""
    ads = TrendForecaster("cte", context_multiplier=1, schema=FeatureSchema.for_case("ads", "cte"))
    act = TrendForecaster("cte")
    assert check_spec(Requirement.CTE, ads, 0.995, "steering") is None
    assert "not produced by a steering estimator" in check_spec(
        Requirement.CTE, act, 0.995, "steering"
    )
    assert "not produced by a cte_he estimator" in check_spec(Requirement.CTE, ads, 0.995)


def test_closed_loop_on_the_circuit_holds_the_car_on_the_road():
    """Fog 90 %, seed 6: without action the car leaves the road at 34.6 s; the monitor (the
    analytic test forecaster: plumbing, not the model) warns and HOLD stops it on the road."""
    from harness.demo_ads import counterfactual_ads
    from harness.sim_driver import run_closed_loop
    from sim.ads.scenarios import AdsScenario

    cfg = ads_config()
    fc = {
        Requirement.CTE: TrendForecaster(
            "cte", context_multiplier=1, schema=FeatureSchema.for_case("ads", "cte")
        )
    }
    sc = AdsScenario(Weather.FOG, 90.0)
    departs = counterfactual_ads(6, "fog", 90.0).first_departure_s
    assert departs == pytest.approx(34.6, abs=0.06)
    on = run_closed_loop(6, cfg, fc, True, scenario=sc, max_s=60.0)
    assert on.action_applied_s is not None and on.stopped_s is not None
    assert on.first_departure_s is None
    assert on.action_applied_s < departs
    assert {a.requirement for a in on.alerts} <= {None, "cte"}


def test_the_emulator_publishes_the_steering_estimate_in_degrees():
    from mavlink_io import messages as m
    from sim.ads.emulation import make_world
    from sim.ads.scenarios import AdsScenario
    from sim.emulator_telemetry import TelemetryBuilder

    w = make_world(AdsScenario(Weather.RAIN, 70.0), seed=3)
    for _ in range(30):
        w.step()
    tel = TelemetryBuilder(w, EstimatorMapping(steer_name="ADS_SA"))
    (msg,) = tel.estimator()
    assert isinstance(msg, m.NamedValueFloat) and msg.name == "ADS_SA"
    assert msg.value == pytest.approx(math.degrees(float(w.sa_est_rad[0])))
    (nan,) = tel.estimator(nan=True)
    assert math.isnan(nan.value)

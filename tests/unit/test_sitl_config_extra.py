"""``--config-extra`` (bench.sitl_campaign): one merge for the SITL companion's config and the
in-process arm's, so both run the same policy (sim/sitl_session.py ``merge_sections``).

Rule: a campaign's trial policy reaches both arms; before, the in-process arm ran the shipped
defaults whatever ``--config-extra`` said, and the agreement check compared two policies."""

from __future__ import annotations

import json

import yaml

from companion.config import config_from_dict, default_config, to_dict
from companion.decisions import Requirement
from geometry import KMWH_04
from sim.sitl_session import merge_sections, write_monitor_config

EXTRA = {
    "requirements": {
        "cte": {
            "enabled": True,
            "threshold_m": 5.0,
            "model": "default:cte",
            "action": "intervene",
            "policy": {"quantile": 0.995, "debounce_cycles": 3},
        }
    },
    "policy": {"cooldown_s": 30.0},
}


def test_a_section_merges_key_by_key_and_a_nested_dict_is_replaced_whole():
    d = merge_sections(to_dict(default_config()), json.loads(json.dumps(EXTRA)))
    assert d["policy"]["cooldown_s"] == 30.0
    assert d["policy"]["quantile"] == default_config().policy.quantile  # the other keys stay
    assert d["requirements"]["cte"]["policy"] == {"quantile": 0.995, "debounce_cycles": 3}
    assert "he" in d["requirements"]  # requirements.he is untouched
    assert merge_sections({"a": 1}, None) == {"a": 1}


def test_the_sitl_companion_and_the_in_process_arm_get_the_same_policy(tmp_path):
    path = write_monitor_config(tmp_path / "m.yaml", KMWH_04, "rover", None, extra=EXTRA)
    sitl = config_from_dict(yaml.safe_load(path.read_text()))
    in_process = config_from_dict(merge_sections(to_dict(default_config()), EXTRA))
    for cfg in (sitl, in_process):
        p = cfg.policy_for(Requirement.CTE)
        assert (p.quantile, p.debounce_cycles, p.cooldown_s) == (0.995, 3, 30.0)
    assert sitl.policy_for(Requirement.HE) == in_process.policy_for(Requirement.HE)

"""A run saved before a config field existed resumes under today's preset, whatever the class default."""

import copy

import pytest

from md_bench.errors import UserError
from md_bench.training.config import make_config
from md_bench.training.run_dir import check_same_config


def test_a_field_added_since_the_run_takes_its_presets_value(tmp_path):
    cfg = make_config("md", "tiny", "three_ring")
    saved = copy.deepcopy(cfg.to_dict())
    del saved["agent"]["md"]["ensemble"]  # added later; tiny sizes it to 1 layer, the class default is 4
    assert cfg.agent.md.ensemble.layers == 1
    check_same_config(tmp_path, saved, cfg)  # no error: the preset's value is what the old run would have had


def test_a_changed_value_is_still_refused(tmp_path):
    cfg = make_config("md", "tiny", "three_ring")
    saved = copy.deepcopy(cfg.to_dict())
    saved["agent"]["md"]["eta"] = 2.0
    with pytest.raises(UserError, match=r"agent\.md\.eta: 2\.0 there"):
        check_same_config(tmp_path, saved, cfg)

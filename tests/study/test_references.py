"""The expert and random references, rolled out in the env over a budget."""

import pytest

from md_bench.errors import UserError
from md_bench.study.references import run_reference


def test_expert_reaches_both_rings_in_its_first_episode():
    ref = run_reference("expert", 0, 25_000)
    # docs/three_ring.md, 100 seeds: ring 2 at steps 13..123, ring 3 at 218..327
    assert 13 <= ref.first_hits[2] <= 123 and 218 <= ref.first_hits[3] <= 327
    assert ref.env_steps == 500 and len(ref.returns) == 1  # stops after the episode that reached ring 3
    assert [t.steps for t in ref.hitting_times()] == [ref.first_hits[2], ref.first_hits[3]]


def test_random_actions_are_censored_at_the_budget():
    ref = run_reference("random", 1, 1_500)
    assert ref.first_hits == {2: None, 3: None}
    assert ref.env_steps == 1_500 and len(ref.returns) == 3
    assert ref.returns[0] == pytest.approx(50.0)  # 500 steps x 0.1 in ring 1
    assert all(t.censored and t.steps == 1_500 for t in ref.hitting_times())


def test_unknown_policy_is_a_user_error():
    with pytest.raises(UserError, match="allowed: expert, random"):
        run_reference("greedy", 0, 10)

"""CRM's batch policy: ``per_state`` (the study's 100·n, the default) or ``fixed`` (100 whatever n)."""

from __future__ import annotations

import numpy as np
import pytest

from rmdsl.errors import RmdslError
from rmdsl.learners import make_config
from rmdsl.runs.config import FIXED_CRM_BATCH
from rmdsl.learners.factory import build, default_batch_size
from rmdsl.learners.resolved_run import ResolvedRun

ANT3 = "rmdsl/Point2D-Task3-v0"  # Ant task 3's machine (7 non-terminal states) on the 2D point mass


def _batch(**settings) -> int:
    config = make_config({"task": ANT3, **settings})
    return default_batch_size(config, ResolvedRun.resolve(config).task)


def test_per_state_is_the_default_and_fixed_ignores_the_number_of_states():
    n = ResolvedRun.resolve(make_config({"task": ANT3})).task.machine.non_terminal_count
    assert n == 7
    assert make_config({"task": ANT3}).crm_batch == "per_state"
    assert _batch() == 100 * n == 700
    assert _batch(crm_batch="fixed") == FIXED_CRM_BATCH == 100
    for algo in ("td3", "tqc", "crossq", "dqn"):
        assert _batch(algo=algo, crm_batch="fixed") == 100
    assert _batch(method="cross", crm_batch="fixed") == _batch(method="cross") == 100
    # An explicit batch_size wins under both policies.
    assert _batch(batch_size=256) == _batch(batch_size=256, crm_batch="fixed") == 256


def test_fixed_is_refused_where_it_cannot_apply():
    with pytest.raises(RmdslError, match="crm_batch=fixed applies to the off-policy learners.*HRM"):
        make_config({"task": ANT3, "method": "hrm", "crm_batch": "fixed"})
    with pytest.raises(RmdslError, match="crm_batch=fixed applies to the off-policy learners.*ppo"):
        make_config({"task": ANT3, "algo": "ppo", "crm_batch": "fixed"})
    with pytest.raises(RmdslError, match="crm_batch must be one of per_state, fixed"):
        make_config({"task": ANT3, "crm_batch": "tiny"})


def test_a_fixed_batch_is_drawn_uniformly_from_the_whole_expansion():
    setup = build(make_config({"task": ANT3, "crm_batch": "fixed", "net_arch": [16], "learning_starts": 0,
                               "buffer_size": 1000}))
    model, k = setup.model, setup.task.machine.num_states
    assert model.batch_size == 100
    model.learn(200)  # real transitions (and a few updates)
    np.random.seed(0)
    counts = np.zeros(k)
    draws = 60
    for _ in range(draws):
        batch = model.replay_buffer.sample(model.batch_size)
        counts += batch.observations.numpy()[:, -k:].sum(axis=0)
    live = [u for u in range(k) if u not in setup.task.machine.terminal]
    expected = draws * 100 / len(live)
    # 6000 draws over 7 states: each count is within 5 standard deviations of uniform.
    sd = np.sqrt(draws * 100 * (1 / len(live)) * (1 - 1 / len(live)))
    assert all(abs(counts[u] - expected) < 5 * sd for u in live), counts
    assert counts[[u for u in range(k) if u not in live]].sum() == 0  # never a terminal state

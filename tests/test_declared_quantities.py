"""Declared quantities (issue 19 item 1): ``quantity``, ``position``, ``term`` and ``cost`` statements.

* The shipped domain files are the built-in tables they replaced, and a
  quantity declared from a MuJoCo body gives the same labels and rewards as
  the built-in one it replaces, on sampled states of every shipped
  Half-Cheetah and Ant task (the body's velocity equals Gymnasium's
  ``x_velocity`` too).
* Every mistake is a located error: in the file when it compiles, and when
  the environment is made for a name the environment lacks (a body, a site,
  an index beyond the observation or ``qpos``), or at the first step for an
  ``info`` key it does not report, naming what it has.
* The fast labelling paths (the wrapper's inlined thresholds, the batched
  vector env) serve declared quantities as they serve built-in ones.
"""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

import rmdsl
from rmdsl.cli import main
from rmdsl.compiler.quantities import COMPUTED_PREFIX, env_quantities, load_domain, shipped_domains
from rmdsl.envs import Labeller, make_env
from rmdsl.envs.adapters import task_quantity_keys
from rmdsl.envs.vec import make_vec_env
from rmdsl.errors import RmdslError, SourceError
from tests.conftest import TASKS

HC = [f"half_cheetah/task{i}.rm" for i in range(1, 6)]
ANT = [f"ant/task{i}.rm" for i in range(1, 4)]


def _write(tmp_path, text: str, name: str = "t.rm"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------- the shipped domains


# What compiler/quantities.py's table said before the domain files replaced it (commit 0b4f705):
# quantity -> info key, reward terms, costs, position, terminates, switch, observation columns, observed.
OLD_TABLES = {
    "HalfCheetah-v5": ({"x": "x_position", "x_velocity": "x_velocity"}, {"reward_ctrl", "reward_forward"},
                       {"reward_ctrl"}, ("x",), False, None, (0,), False),
    "Ant-v5": ({"x": "x_position", "y": "y_position", "x_velocity": "x_velocity", "y_velocity": "y_velocity",
                "distance_from_origin": "distance_from_origin"},
               {"reward_ctrl", "reward_forward", "reward_contact", "reward_survive"},
               {"reward_ctrl", "reward_contact"}, ("x", "y"), True, "terminate_when_unhealthy", (0, 1), False),
}
OLD_TABLES["rmdsl/PointMass1D-v0"] = OLD_TABLES["rmdsl/PointMass1DDiscrete-v0"] = (
    *OLD_TABLES["HalfCheetah-v5"][:6], (0,), True)
OLD_TABLES["rmdsl/PointMass2D-v0"] = OLD_TABLES["rmdsl/PointMass2DDiscrete-v0"] = (
    OLD_TABLES["Ant-v5"][0], {"reward_ctrl", "reward_forward"}, {"reward_ctrl"}, ("x", "y"), False, None, (0, 1), True)


@pytest.mark.parametrize("env_id", sorted(OLD_TABLES))
def test_the_shipped_domains_are_the_old_tables(env_id):
    d = env_quantities(env_id)
    keys, terms, costs, position, terminates, switch, columns, observed = OLD_TABLES[env_id]
    assert d.info_keys == keys and d.reward_terms == terms and d.nonpositive_terms == costs
    assert (d.position, d.terminates, d.termination_switch) == (position, terminates, switch)
    assert (d.observation_columns, d.positions_observed_by_default) == (columns, observed)


def test_every_shipped_domain_names_what_its_env_reports():
    """Info keys and reward terms are keys of the env's step info; bodies and indices exist (the env checks)."""
    import rmdsl.envs  # noqa: F401 - registers the point masses

    from rmdsl.envs.quantities import QuantityReader

    for env_id, domain in shipped_domains().items():
        env = gym.make(env_id)
        try:
            QuantityReader(env, env_id, domain.quantities)  # raises for a body, site or index the env lacks
            env.reset(seed=0)
            info = env.step(env.action_space.sample())[4]
            for q in domain.quantities.values():
                assert q.computed or q.info_key in info, (env_id, q.name)
            assert domain.reward_terms <= set(info), env_id
        finally:
            env.close()


# ------------------------------------------------- the same labels as built in


def _declared_variant(rel: str) -> str:
    """The shipped task with its positions declared from the torso body instead of the built-in x, y."""
    text = (TASKS / rel).read_text()
    axes = ("x",) if rel.startswith("half") else ("x", "y")
    decl = "".join(f'quantity torso_{a} = body["torso"].{a}\n' for a in axes)
    decl += f"position {', '.join('torso_' + a for a in axes)}\n"
    out = []
    for line in text.splitlines():
        if line.startswith(("prop ", "start ")):
            for a in axes:
                line = re.sub(rf"\b{a}\b", f"torso_{a}", line)
        out.append(line)
        if line.startswith("max_steps"):
            out.append(decl)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("rel", HC + ANT)
def test_a_body_declared_position_gives_the_built_in_labels_and_rewards(rel, tmp_path):
    variant = _write(tmp_path, _declared_variant(rel))
    declared, built_in = make_env(variant), make_env(TASKS / rel)
    assert declared.task.declared_quantities and not built_in.task.declared_quantities
    assert declared.machine.num_states == built_in.machine.num_states
    rng = np.random.default_rng(0)
    dim = len(built_in.task.env_info.position)
    seen = set()
    for episode in range(3):
        _, ia = declared.reset(seed=episode)
        _, ib = built_in.reset(seed=episode)
        # The start was drawn and placed alike: through the torso's root joint and through qpos.
        assert ia[COMPUTED_PREFIX + "torso_x"] == ib["x_position"]
        assert ia["rm_valuation"] == ib["rm_valuation"]
        for t in range(150):
            if t % 10 == 0:  # sampled states: both robots teleported to the same random place
                spot = rng.uniform(-4, 12, dim) if dim == 1 else rng.uniform(-3, 3, dim)
                for env in (declared, built_in):
                    base = env.unwrapped
                    qpos = base.data.qpos.copy()
                    qpos[:dim] = spot
                    base.set_state(qpos, base.data.qvel.copy())
            action = rng.uniform(-1, 1, declared.action_space.shape)
            _, ra, ta, _, ia = declared.step(action)
            _, rb, tb, _, ib = built_in.step(action)
            assert ia[COMPUTED_PREFIX + "torso_x"] == ib["x_position"]
            assert (ia["rm_valuation"], ia["rm_state"], ia["rm_next_state"]) == (
                ib["rm_valuation"], ib["rm_state"], ib["rm_next_state"])
            assert ra == rb and ta == tb
            seen.add(ia["rm_valuation"])
            if ta:
                break
    assert len(seen) >= 2  # the sampled states reach other valuations than "nothing holds"

def test_a_body_velocity_is_gymnasiums_x_velocity(tmp_path):
    """Finite differences over the env step, (after - before) / dt, as HalfCheetah-v5 computes x_velocity."""
    path = _write(tmp_path, 'task v\nenv "HalfCheetah-v5"\nquantity vx = body["torso"].vx\n'
                            "prop fast = vx > 1\nprop slow = x_velocity <= 1\nspec F (fast & slow)\n")
    env = make_env(path)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(200):
        info = env.step(rng.uniform(-1, 1, 6))[4]
        assert info[COMPUTED_PREFIX + "vx"] == info["x_velocity"]
    assert env.labeller.valuation_id(env.labeller.values(info)) == info["rm_valuation"]


# ----------------------------------------------------------- the fast paths


REACHER_PROBE = """task probe "every shape the fast path knows, over declared quantities"
env "Reacher-v5"
quantity vx = body["fingertip"].vx
quantity angle = qpos[0]
quantity o2 = obs[2]
point A = (0.1, 0.1)
prop p1 = near(A, 0.1)
prop p2 = tip_x >= 0
prop p3 = -0.05 < tip_y <= 0.1
prop p4 = dist(A) < 0.15 & !p2
prop p5 = abs(vx) > 0.5 | angle > 0
prop p6 = o2 > 0
spec p1 then p2 then p3 then p4 then p5 then p6
"""


def test_declared_quantities_on_the_fast_and_the_batched_paths(tmp_path):
    task = rmdsl.load_task(_write(tmp_path, REACHER_PROBE))
    assert task.label_plan.thresholds and task.label_plan.discs and task.label_plan.general
    single = make_env(task)
    vec = make_vec_env(task, 2, seed=4, batched=True)
    other = make_vec_env(task, 2, seed=4, batched=False)
    labeller = Labeller(task, task_quantity_keys(task, "Reacher-v5"))
    single.reset(seed=4)
    vec.reset()
    other.reset()
    rng = np.random.default_rng(4)
    for _ in range(60):
        action = rng.uniform(-1, 1, 2)
        info = single.step(action)[4]
        # The wrapper's inlined fast path, the labeller's scalar paths and its batched path agree.
        assert labeller.info_valuation(info) == labeller.valuation_id(labeller.values(info)) == info["rm_valuation"]
        both = np.stack([action, -action]).astype(np.float32)
        _, rewards, _, infos = vec.step(both)
        _, rewards2, _, infos2 = other.step(both)
        assert [i["rm_valuation"] for i in infos] == [i["rm_valuation"] for i in infos2]
        np.testing.assert_array_equal(rewards, rewards2)
    vec.close()
    other.close()


def test_obs_and_qpos_sources_on_the_point_mass(tmp_path):
    text = (TASKS / "half_cheetah" / "task1.rm").read_text()
    text = text.replace("prop at_b = x >= B", "quantity seen = obs[0]\nquantity held = qpos[0]\nprop at_b = seen >= B")
    text = text.replace("prop at_a = x <= A", "prop at_a = held <= A")
    declared = make_env(_write(tmp_path, text), env_id="rmdsl/PointMass1D-v0")
    built_in = make_env("rmdsl/Point1D-Task1-v0")
    for env in (declared, built_in):
        env.reset(seed=2)
    rewards = [[], []]
    for t in range(400):
        action = np.array([1.0 if (t // 60) % 2 == 0 else -1.0], dtype=np.float32)
        for out, env in zip(rewards, (declared, built_in)):
            out.append(env.step(action)[1])
    assert rewards[0] == rewards[1] and 1000.0 in rewards[0]


# ------------------------------------------------------------ compile errors

BASE = 'task t\nenv "MyEnv-v0"\n'
COMPILE_ERRORS = [
    ('quantity q = bod["torso"].x\nprop p = q > 1\nspec F p\n', "unknown source 'bod'", 3, 14, "did you mean 'body'?"),
    ('quantity q = body["torso"].w\nprop p = q > 1\nspec F p\n', "unknown field 'w'", 3, 14, "fields: x, y, z"),
    ('quantity q = body["torso"]\nprop p = q > 1\nspec F p\n', "needs a field", 3, 14, 'body["torso"].x'),
    ('quantity q = obs["a"]\nprop p = q > 1\nspec F p\n', "takes an index", 3, 14, None),
    ("quantity q = obs[1.5]\nprop p = q > 1\nspec F p\n", "takes an index", 3, 14, None),
    ("quantity q = info[3]\nprop p = q > 1\nspec F p\n", "takes a key in quotes", 3, 14, None),
    ("quantity q = obs[0].x\nprop p = q > 1\nspec F p\n", "has no fields", 3, 14, None),
    ("quantity q = obs[0] else qpos[0]\nprop p = q > 1\nspec F p\n", "never used", 3, 26, "info source first"),
    ("quantity q = obs[0]\nquantity q = obs[1]\nprop p = q > 1\nspec F p\n", "duplicate quantity 'q'", 4, 10, None),
    ("quantity q = obs[0]\nposition r\nprop p = q > 1\nspec F p\n", "'r' is not a declared quantity", 4, 10, None),
    ("quantity q = obs[0]\nprop p = r > 1\nspec F p\n", "unknown name 'r'", 4, 10, None),
    ("quantity q = obs[0]\npoint A = (1, 2)\nprop p = q > 1\nspec F p\n", "declares no position", 4, 11, "position"),
    ("quantity q = obs[0]\nprop p = near(A, 1)\nspec F p\n", "needs an environment with known position", 4, 10,
     "position"),
    ("quantity q = obs[0]\nstart q ~ uniform(0, 1)\nprop p = q > 1\nspec F p\n", "declares none", 4, 1, "position q"),
    ("quantity q = obs[0]\nterm gain\nprop p = q > 1\nspec F p\nreward step gian\n", "unknown reward term 'gian'",
     7, 13, "did you mean 'gain'?"),
    ("term gain\ncost gain\nprop p = x > 1\nspec F p\n", "declared twice", 4, 6, None),
    ("quantity q = obs[0]\npoint q = 1\nprop p = q > 1\nspec F p\n", "already defined as a quantity", 4, 7, None),
]


@pytest.mark.parametrize("body,message,line,col,hint", COMPILE_ERRORS)
def test_bad_declarations_are_located_compile_errors(body, message, line, col, hint):
    with pytest.raises(SourceError) as err:
        rmdsl.parse_and_compile(BASE + body, "t.rm")
    e = err.value
    assert message in e.message, e.render()
    assert (e.span.line, e.span.column) == (line, col), e.render()
    if hint:
        assert hint in (e.hint or ""), e.render()


def test_a_task_cannot_declare_a_domain_quantity_again():
    text = 'task t\nenv "HalfCheetah-v5"\nquantity x = body["torso"].x\nprop p = x > 1\nspec F p\n'
    with pytest.raises(SourceError, match=r"'x' is already a quantity of this environment \(.*half_cheetah.domain:\d+\)"):
        rmdsl.parse_and_compile(text, "t.rm")


def test_undeclared_names_on_an_unknown_env_stay_info_keys():
    """Without declarations a name is the info key of that name (rmdsl's old rule); with some, names are checked."""
    task = rmdsl.parse_and_compile(BASE + "prop p = anything > 1\nspec F p\nreward step whatever\n")
    assert task.env_info is None and task.quantities == {"anything"}
    task = rmdsl.parse_and_compile(BASE + "quantity q = obs[0]\nprop p = q > 1\nspec F p\nreward step whatever\n")
    assert task.env_info.position == () and task.env_info.reward_terms == frozenset()  # terms still open


def test_a_domain_file_with_a_mistake_is_a_located_error(tmp_path):
    path = _write(tmp_path, 'domain "My-v0" {\n    terminate = true\n}\nposition x\nquantity x = obs[0]\n', "my.domain")
    with pytest.raises(SourceError, match="unknown domain setting 'terminate'") as err:
        load_domain(path)
    assert err.value.span.line == 2 and "did you mean 'terminates'" in err.value.hint
    good = _write(tmp_path, 'domain "My-v0", "My-v1" { observation_columns = [3] }\nposition x\nquantity x = obs[3]\n'
                            "cost c\n", "ok.domain")
    domains = load_domain(good)
    assert set(domains) == {"My-v0", "My-v1"} and domains["My-v0"].nonpositive_terms == {"c"}
    assert domains["My-v0"].position_columns({}) is None  # MuJoCo-style: positions left out unless kept


# --------------------------------------------------- errors when the env is made

ENV_ERRORS = [
    ('quantity q = body["torsoo"].x', "HalfCheetah-v5 has no body 'torsoo'", "its bodies: torso, bthigh"),
    ('quantity q = site["tip"].x', "HalfCheetah-v5 has no site 'tip'", "it has no sites"),
    ("quantity q = obs[17]", "obs[17] is outside the observation: HalfCheetah-v5's observation has 17 elements", None),
    ("quantity q = qpos[9]", "qpos[9] is outside qpos: HalfCheetah-v5 has 9", None),
    ("quantity q = qvel[99]", "qvel[99] is outside qvel", None),
    ('quantity q = info["nope"]', "HalfCheetah-v5's step info has no key 'nope'", "its info has: reward_ctrl, "),
]


@pytest.mark.parametrize("decl,message,hint", ENV_ERRORS)
def test_a_name_the_env_lacks_is_located_and_names_what_it_has(decl, message, hint, tmp_path, capsys):
    path = _write(tmp_path, f'task t\nenv "HalfCheetah-v5"\n{decl}\nprop p = q > 1\nspec F p\n')
    with pytest.raises(SourceError) as err:
        env = make_env(path)
        env.reset(seed=0)
        env.step(np.zeros(6))  # an info key is only known at the first step
    e = err.value
    assert message in e.message and (e.span.line, e.span.column) == (3, 14) and e.filename.endswith("t.rm")
    if hint:
        assert hint in e.hint, e.render()
    assert main(["env", str(path), "--steps", "3", "--quiet"]) == 2
    assert f"t.rm:3:14: error: {message}" in capsys.readouterr().err


def test_mujoco_sources_need_a_mujoco_env(tmp_path):
    path = _write(tmp_path, 'task t\nenv "CartPole-v1"\nquantity q = body["pole"].x\nprop p = q > 1\nspec F p\n')
    with pytest.raises(SourceError, match="needs a MuJoCo environment; CartPole-v1 is not one"):
        make_env(path)
    # The observation serves any env: CartPole's pole angle.
    path = _write(tmp_path, 'task t\nenv "CartPole-v1"\nquantity angle = obs[2]\nprop tilted = abs(angle) > 0.1\n'
                            "spec F tilted\nreward complete 1\n")
    env = make_env(path)
    obs, info = env.reset(seed=0)
    assert info[COMPUTED_PREFIX + "angle"] == float(obs[2])
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(1)
        assert info[COMPUTED_PREFIX + "angle"] == float(obs[2])
        if terminated:
            break
    assert terminated and info["rm_labels"] == ("tilted",) or info["rm_env_terminated"]


def test_a_reward_term_the_step_info_lacks_names_what_it_has(tmp_path):
    path = _write(tmp_path, 'task t\nenv "CartPole-v1"\nquantity angle = obs[2]\nterm gain\n'
                            "prop p = angle > 1\nspec F p\nreward step gain\n")
    env = make_env(path)
    env.reset(seed=0)
    with pytest.raises(RmdslError, match=r"reward term 'gain' is not in CartPole-v1's step info; its info has: nothing"):
        env.step(0)


def test_a_start_on_a_quantity_no_joint_moves_is_refused(tmp_path):
    path = _write(tmp_path, 'task t\nenv "Reacher-v5"\npoint A = (0.1, 0.1)\nstart tip_x ~ uniform(0, 0.1)\n'
                            "prop p = near(A, 0.02)\nspec F p\n")
    with pytest.raises(RmdslError, match="Reacher-v5 cannot be placed along any position quantity"):
        make_env(path)


def test_a_body_declared_start_places_the_body(tmp_path):
    """The Ant's torso through its free joint, the Pusher's object through its slide joints."""
    ant = _write(tmp_path, 'task t\nenv "Ant-v5"\nquantity tx = body["torso"].x\nquantity ty = body["torso"].y\n'
                           "position tx, ty\nstart tx = 1.5\nstart ty ~ uniform(-1, -0.5)\n"
                           "point A = (2, 0)\nprop p = near(A, 0.5)\nspec F p\n", "ant.rm")
    env = make_env(ant)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert info[COMPUTED_PREFIX + "tx"] == pytest.approx(1.5, abs=1e-12)
        assert -1 <= info[COMPUTED_PREFIX + "ty"] <= -0.5
        assert env.unwrapped.data.qpos[0] == pytest.approx(1.5, abs=1e-12)
    pusher = make_env("rmdsl/Pusher-Task1-v0")
    for seed in range(3):
        _, info = pusher.reset(seed=seed)
        assert 0.15 <= info[COMPUTED_PREFIX + "object_x"] <= 0.3
        assert -0.25 <= info[COMPUTED_PREFIX + "object_y"] <= -0.15
        np.testing.assert_allclose(pusher.unwrapped.data.body("object").xpos[:2],
                                   [info[COMPUTED_PREFIX + "object_x"], info[COMPUTED_PREFIX + "object_y"]], atol=1e-12)


def test_an_undeclared_name_the_info_lacks_says_to_declare_it(tmp_path):
    path = _write(tmp_path, 'task t\nenv "CartPole-v1"\nprop p = angle > 1\nspec F p\n')
    env = make_env(path)
    _, info = env.reset(seed=0)
    assert np.isnan(info["angle"])  # at reset: unknown, and the labels at reset move nothing
    with pytest.raises(RmdslError, match=r"reads 'angle', which is not declared, .* `quantity angle = obs\[0\]`"):
        env.step(0)

"""The JAX backend (``backend: sbx``): the same CRM samples, run files and learning as the torch one.

* Without the ``jax`` extra, ``rmc train --backend sbx`` stops at once with
  the pip command (the module is hidden through ``sys.modules``).
* Keys SBX cannot honour are refused by name; ``device`` maps to JAX devices.
* Every learner, on either backend, hands its update exactly the same
  counterfactual batch for the same buffer contents and RNG state, and that
  batch is the machine's own expansion of the stored real steps (computed
  here from the machine's definition); the buffer's memory stays within
  1.2x a plain replay buffer's.
* A tiny SBX run checkpoints, resumes where it stopped, and ``rmc eval``
  (with a video) uses it.
* SBX SAC-CRM learns toy task 1 within the torch SAC-CRM test's budget.
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import configure
from stable_baselines3.common.save_util import load_from_pkl

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.learners import evaluate, make_config, train
from rmdsl.learners.crm_buffer import CRMReplayBuffer
from rmdsl.learners.factory import build, build_env, load_model
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.run_dir import RunDir
from tests.test_learning import BUDGET, SETTINGS

HAVE_SBX = importlib.util.find_spec("sbx") is not None and importlib.util.find_spec("jax") is not None
needs_sbx = pytest.mark.skipif(not HAVE_SBX, reason="the jax extra (sbx, jax) is not installed")

CONTINUOUS = ("sac", "td3", "ddpg", "tqc", "crossq")


# -- the extra ---------------------------------------------------------------
@pytest.mark.parametrize("module", ["sbx", "jax"])
def test_without_the_jax_extra_train_names_the_pip_command(tmp_path, capsys, monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # `import sbx` now raises ModuleNotFoundError
    monkeypatch.delitem(sys.modules, "rmdsl.learners.sbx_backend", raising=False)
    # `from rmdsl.learners import sbx_backend` reads the package's attribute before sys.modules:
    # once an earlier test imported the backend, only removing the attribute makes it import again.
    import rmdsl.learners

    monkeypatch.delattr(rmdsl.learners, "sbx_backend", raising=False)
    out = tmp_path / "run"
    code = main(["train", "rmdsl/Point1D-Task1-v0", "--backend", "sbx", "--steps", "100", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert 'pip install "rmdsl[jax]"' in err and repr(module) in err
    assert not out.exists()  # it failed before making the run directory


# -- settings ----------------------------------------------------------------
@pytest.mark.parametrize(
    "settings,named",
    [
        ({"normalize_obs": True}, "normalize_obs"),
        ({"algo": "ddpg", "param_noise": 0.2}, "param_noise"),
        ({"algo": "ddpg", "critic_l2": 0.01}, "critic_l2"),
        ({"algo": "ddpg", "critic_lr": 1e-3, "actor_lr": 1e-4}, "actor_lr, critic_lr"),
        ({"device": "cuda"}, "device 'cuda'"),
        ({"device": "mps"}, "device 'mps'"),
        ({"algo": "ppo"}, "not ppo"),
        ({"algo": "dqn"}, "not dqn"),
        ({"method": "hrm"}, "HRM"),
    ],
)
def test_what_sbx_cannot_honour_is_refused_by_name(settings, named):
    with pytest.raises(RmdslError) as info:
        make_config({"task": "rmdsl/Point1D-Task1-v0", "backend": "sbx", **settings})
    assert named in str(info.value)


def test_jax_device_names_are_refused_on_the_torch_backend():
    with pytest.raises(RmdslError, match="names a JAX device"):
        make_config({"task": "rmdsl/Point1D-Task1-v0", "device": "gpu"})
    with pytest.raises(RmdslError, match="backend must be one of sb3, sbx"):
        make_config({"task": "rmdsl/Point1D-Task1-v0", "backend": "jax"})


@needs_sbx
def test_device_maps_to_jax_devices(tmp_path, capsys):
    import jax

    from rmdsl.learners.sbx_backend import jax_device

    assert jax_device("auto") is None  # JAX's own default
    assert jax_device("cpu") == jax.devices("cpu")[0]
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    if gpus:
        assert jax_device("gpu") == gpus[0]
    else:  # never required: asking for one is a clear error, before any run file
        out = tmp_path / "run"
        code = main(["train", "rmdsl/Point1D-Task1-v0", "--backend", "sbx", "--set", "device=gpu", "--steps", "10",
                     "--out", str(out), "--no-progress"])
        assert code == 2 and "JAX has 0 GPU(s)" in capsys.readouterr().err and not out.exists()
    with pytest.raises(RmdslError, match="JAX has"):
        jax_device(f"gpu:{len(gpus)}")


# -- the CRM buffer on every backend ------------------------------------------------
BUFFER = {"task": "rmdsl/Point1D-Task3-v0", "method": "crm", "shaping": True, "buffer_size": 20_000,
          "learning_starts": 0, "net_arch": [16], "progress": False}
STEPS = 600  # real transitions stored


def _real_transitions(seed: int = 0):
    """Real steps of the toy task with random actions, as SB3 hands them to ``buffer.add``."""
    config = make_config(BUFFER)
    env = build_env(ResolvedRun.resolve(config), shaped=False)
    rng = np.random.default_rng(seed)
    out = []
    obs, _ = env.reset(seed=seed)
    for _ in range(STEPS):
        action = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        nxt, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        out.append((obs[None], nxt[None], action[None], np.array([reward]), np.array([done]), [info]))
        obs = env.reset()[0] if done else nxt
    env.close()
    return out


class _Captured(Exception):
    """Stops a learner's ``train`` once the batch for its update has been recorded."""


def _batch_the_update_gets(model) -> dict[str, np.ndarray]:
    """The batch ``model.train`` hands its update, as numpy arrays (the update itself never runs).

    Torch learners update from what ``replay_buffer.sample`` returns; SBX's
    convert that to numpy and pass it to their jitted ``_train``, which is
    where it is read here.
    """
    captured = {}
    fields = ("observations", "actions", "next_observations", "dones", "rewards")
    if type(model).__module__.startswith("sbx"):
        from sbx.common.type_aliases import ReplayBufferSamplesNp

        def record(*args, **kwargs):
            data = next(a for a in (*args, *kwargs.values()) if isinstance(a, ReplayBufferSamplesNp))
            captured.update({f: np.asarray(getattr(data, f)).reshape(len(data.observations), -1) for f in fields})
            raise _Captured

        model._train = record  # shadows the jitted classmethod for this instance only
    else:
        sample = model.replay_buffer.sample

        def record(*args, **kwargs):
            data = sample(*args, **kwargs)
            captured.update({f: getattr(data, f).numpy().reshape(len(data.observations), -1) for f in fields})
            raise _Captured

        model.replay_buffer.sample = record
    model.set_logger(configure(None, []))
    np.random.seed(1234)
    with pytest.raises(_Captured):
        model.train(gradient_steps=1, batch_size=model.batch_size)
    return captured


@pytest.fixture(scope="module")
def filled_models():
    backends = ("sb3", "sbx") if HAVE_SBX else ("sb3",)
    transitions = _real_transitions()
    models = {}
    for backend in backends:
        for algo in CONTINUOUS:
            if (algo, backend) == ("ddpg", "sbx"):
                continue  # SBX's DDPG is its TD3 class with other settings: the same train(), ~10 s more to build
            setup = build(make_config(BUFFER, {"algo": algo, "backend": backend}))
            for t in transitions:
                setup.model.replay_buffer.add(*t)
            models[(algo, backend)] = setup
    return models, transitions


def test_every_backend_gets_the_same_counterfactual_batch(filled_models):
    models, transitions = filled_models
    if not HAVE_SBX:
        pytest.skip("the jax extra is not installed: only the torch learners compared")
    batches = {key: _batch_the_update_gets(setup.model) for key, setup in models.items()}
    reference = batches[("sac", "sb3")]
    n = models[("sac", "sb3")].batch_size
    assert n == 100 * models[("sac", "sb3")].task.machine.non_terminal_count  # the study's per-state batch
    for key, batch in batches.items():
        for name, value in batch.items():
            assert value.shape == reference[name].shape and value.dtype == reference[name].dtype, (key, name)
            np.testing.assert_array_equal(value, reference[name], err_msg=f"{key} {name}")
    _check_against_the_machine(reference, models[("sac", "sb3")], transitions)


def _check_against_the_machine(batch, setup, transitions):
    """Each sampled experience is a stored real step seen from some machine state (the definition)."""
    task = setup.task
    m = task.machine
    k = m.num_states
    run = ResolvedRun.resolve(make_config(BUFFER), task)
    phi, gamma = run.potentials, 0.99
    by_action = {t[2][0].tobytes(): t for t in transitions}  # random float actions identify the step
    states_seen = set()
    for i in range(len(batch["actions"])):
        obs, act, nxt = batch["observations"][i], batch["actions"][i], batch["next_observations"][i]
        step = by_action[act.astype(np.float32).tobytes()]
        real_obs, real_next, info = step[0][0], step[1][0], step[5][0]
        np.testing.assert_array_equal(obs[:-k], real_obs[:-k])
        np.testing.assert_array_equal(nxt[:-k], real_next[:-k])
        u = int(np.argmax(obs[-k:]))
        assert obs[-k:].sum() == 1 and u not in m.terminal
        labels = m.tables.labels_of(int(info["rm_valuation"]))
        u2, r = m.step(u, labels, dict(zip(m.tables.reward_terms, info["rm_terms"])))
        env_terminated = bool(info["rm_env_terminated"])
        r += gamma * (0.0 if env_terminated else phi[u2]) - phi[u]  # the CRM shaping term
        assert int(np.argmax(nxt[-k:])) == u2 and nxt[-k:].sum() == 1
        assert batch["rewards"][i, 0] == pytest.approx(r, rel=1e-5, abs=1e-4)
        assert bool(batch["dones"][i, 0]) == (u2 in m.terminal or env_terminated)
        states_seen.add(u)
    assert len(states_seen) == m.non_terminal_count  # drawn from the whole expansion


def _array_bytes(buffer) -> int:
    return sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray))


def test_crm_memory_stays_within_1_2x_a_plain_buffer_on_every_backend(filled_models):
    models, _ = filled_models
    for key, setup in models.items():
        buf = setup.model.replay_buffer
        assert isinstance(buf, CRMReplayBuffer), key
        plain = ReplayBuffer(BUFFER["buffer_size"], buf.observation_space, buf.action_space, device="cpu")
        ratio = _array_bytes(buf) / _array_bytes(plain)
        assert ratio <= 1.2, (key, ratio)
        assert _array_bytes(buf) >= buf.nbytes  # every stored array counted


# -- run directories ---------------------------------------------------------------
FAST = ["--set", "net_arch=[64, 64]", "--set", "learning_starts=100", "--set", "max_episode_steps=100",
        "--set", "eval_episodes=1", "--set", "buffer_size=5000", "--set", "eval_every=150", "--no-progress"]


@needs_sbx
def test_sbx_run_checkpoints_resumes_and_evaluates(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--backend", "sbx", "--steps", "300",
                 "--out", str(out), "--set", "checkpoint_every=150", *FAST]) == 0
    run = RunDir(out)
    first = run.latest_checkpoint()
    assert first.name == "step-000000300" and (out / "final_model.zip").exists()
    before = load_from_pkl(first / "replay_buffer.pkl")  # (resume prunes old checkpoints)
    assert main(["train", "--resume", str(out), "--steps", "500", "--no-progress"]) == 0
    assert "resuming from checkpoint step-000000300" in capsys.readouterr().err
    last = run.latest_checkpoint()
    assert last.name == "step-000000500"
    # The resumed run kept its experience: the buffer holds the first 300 steps and 200 more.
    after = load_from_pkl(last / "replay_buffer.pkl")
    assert isinstance(after, CRMReplayBuffer) and before.pos == 300 and after.pos == 500
    np.testing.assert_array_equal(after.env_obs[:300], before.env_obs[:300])
    rows = run.read_rows("episodes.csv")
    assert sum(int(r["length"]) for r in rows) == 500  # every step in one row, none twice
    assert [int(r["step"]) for r in run.read_rows("eval.csv")] == [150, 300, 450]
    capsys.readouterr()
    video = tmp_path / "toy.mp4"
    assert main(["eval", str(out), "--episodes", "2", "--video", str(video)]) == 0
    report = capsys.readouterr().out
    assert "final_model.zip" in report and "completions:" in report
    assert b"ftyp" in video.read_bytes()[:64]


# -- learning --------------------------------------------------------------------------
def _final_eval(tmp_path, seed: int, **overrides) -> dict:
    """Trains toy task 1 with the torch SAC-CRM test's settings and budget; 1000-step evaluation."""
    out = tmp_path / f"run-{seed}"
    config = make_config(SETTINGS, {"method": "crm", "seed": seed, **overrides})
    assert train(config, out).steps == BUDGET
    evaluation = make_config(SETTINGS, {"method": "crm", "seed": seed, "max_episode_steps": 1000, **overrides})
    run = ResolvedRun.resolve(evaluation)
    env = build_env(run, shaped=False)
    model = load_model(run, out / "final_model.zip", env)
    return evaluate(model, env, episodes=3, seed=1000 + seed)


@needs_sbx
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_sbx_sac_crm_makes_five_round_trips_within_the_torch_budget(tmp_path, seed):
    result = _final_eval(tmp_path, seed, backend="sbx")
    assert result["mean_completions"] >= 5, result  # per 1000-step episode


def test_an_unknown_device_lists_the_jax_devices_too(capsys):
    from rmdsl.cli import main

    assert main(["train", "rmdsl/Point1D-Task1-v0", "--backend", "sbx", "--set", "device=tpu", "--steps", "10"]) == 2
    err = capsys.readouterr().err
    assert "gpu or gpu:N (JAX, backend sbx)" in err and "got 'tpu'" in err

"""A tour of the Python API: compile, check, step, compare, draw, wrap an env.

Run from the repository root: ``python examples/python_api.py``.
"""

from pathlib import Path

import rmdsl

ROOT = Path(__file__).resolve().parents[1]

# A bare LTLf formula compiles to its minimal DFA.
m = rmdsl.compile_formula("F(a & X F b) & G !c")
print(m.num_states, "states; accepts a, -, b:", m.accepts([{"a"}, set(), {"b"}]))

# A task file: environment binding, propositions, machine.
task = rmdsl.load_task(ROOT / "tasks/half_cheetah/task1.rm")
print(task.name, task.env_id, task.propositions, task.machine.non_terminal_count, "non-terminal states")

# The same machine as the original code's file, under a renaming.
ref = rmdsl.load_legacy(ROOT / "examples/reference/legacy_rm/half_cheetah_t1.txt")
print("equivalent to the reference:", rmdsl.equivalent(task.machine, ref, rename={"c": "at_b", "d": "at_a"}))

# Step the machine by hand: labels of the new state, env info for reward terms.
u = task.machine.initial
for x in (0.0, 2.5, -2.5):
    u, r = task.machine.step(u, task.labels({"x": x}), info={"reward_ctrl": -0.1})
    print(f"x={x:+.1f} -> state {u}, reward {r}")

# The Gymnasium environment of the task, on the cheap toy domain.
env = rmdsl.make_env(task, env_id="rmdsl/PointMass1D-v0")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
print("obs", obs.round(2), "machine state", info["rm_next_state"], "reward", round(reward, 3))

print(rmdsl.render.to_dot(task.machine)[:200], "...")

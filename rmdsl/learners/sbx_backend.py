"""The JAX backend (``backend: sbx``): SBX's off-policy learners behind rmdsl's factory.

SBX, the JAX port of stable-baselines3, keeps SB3's learning loop
(``OffPolicyAlgorithm.collect_rollouts``, callbacks, ``save``/``load``,
``save_replay_buffer``) and replaces the networks and the update with
JIT-compiled JAX. Its algorithms take SB3 replay-buffer classes (they build
them on the CPU and convert each sample to numpy), so
:class:`~rmdsl.learners.crm_buffer.CRMReplayBuffer` serves them unchanged:
the counterfactual samples are the very arrays the torch learners get. Run
directories, checkpoints, ``--resume`` and ``rmc eval`` go through the same
code as for SB3, since an SBX model saves its (pickled) JAX state in the
same ``model.zip``.

Everything that imports JAX lives here, and this module is imported only for
``backend: sbx``: without the ``jax`` extra the import fails with a
``ModuleNotFoundError`` for ``sbx`` (or ``jax``), which the CLI turns into
``pip install "rmdsl[jax]"``.

SBX has SAC, TD3, DDPG, TQC and CrossQ (and DQN and PPO, which rmdsl does
not route here; the registry, :data:`rmdsl.runs.algorithms.ALGORITHMS`, names
SBX's class of each algorithm it offers). Deliberate
choices, where SBX's defaults differ from SB3's:

* DDPG: SBX's critic learning rate defaults to 1e-3; here both networks use
  ``learning_rate``, as SB3's DDPG does (``qf_learning_rate=None``).
* ``device``: JAX places arrays itself; ``cpu``, ``gpu``/``gpu:N`` or
  ``auto`` (JAX's default device, a GPU where jaxlib has one) choose the
  default device of the process (:func:`select_device`). The torch side of
  SBX (the replay buffer's sample tensors) always stays on the CPU.
* ``activation`` maps to the flax function of the same name
  (:data:`rmdsl.runs.algorithms.ACTIVATIONS`).
* ``torch_threads`` still limits torch (which samples the buffer); JAX's
  CPU thread pool is XLA's own.

Keys SBX cannot honour (``normalize_obs``, the baselines-DDPG keys, torch
device names) are refused by :meth:`TrainConfig.validate
<rmdsl.runs.config.TrainConfig.validate>`, never ignored.
"""

from __future__ import annotations

import jax

from rmdsl.errors import RmdslError


def jax_device(device: str) -> jax.Device | None:
    """The JAX device a config's ``device`` names (``None``: JAX's own default).

    Raises:
        RmdslError: ``gpu``/``gpu:N`` where JAX has no such GPU (the message
            names what JAX has), or a device name JAX does not take.
    """
    if device == "auto":
        return None
    if device == "cpu":
        return jax.devices("cpu")[0]
    kind, _, index = device.partition(":")
    if kind != "gpu":
        raise RmdslError(f"device {device!r}: backend sbx takes cpu, gpu, gpu:N or auto")
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:  # jaxlib without a GPU plugin, or no GPU
        gpus = []
    k = int(index or 0)
    if k >= len(gpus):
        have = ", ".join(str(d) for d in jax.devices()) or "none"
        raise RmdslError(
            f"device {device!r}: JAX has {len(gpus)} GPU(s) here (its devices: {have}); use device=cpu or device=auto "
            "(a GPU needs a CUDA build of jaxlib, e.g. pip install \"jax[cuda12]\")"
        )
    return gpus[k]


def select_device(device: str) -> None:
    """Makes the device ``device`` names JAX's default for this process (see :func:`jax_device`).

    SBX creates its parameters and runs its jitted updates on JAX's default
    device; a process trains or evaluates one run, so the setting is global.
    """
    jax.config.update("jax_default_device", jax_device(device))


#: Constructor settings that make SBX's learners match their SB3 counterparts:
#: one learning rate for actor and critics (SBX's DDPG would use 1e-3 for its critic).
MATCH_SB3 = {"qf_learning_rate": None}

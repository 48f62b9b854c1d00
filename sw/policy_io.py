"""Trained policies as plain weight files the host can run without SB3.

Training (``armreflex.training``) exports each policy network it ships to an
``.npz`` holding ``W0, b0, W1, b1, …`` (PyTorch ``(out, in)`` layout) and a
JSON header, loaded with ``allow_pickle=False``. The host side (this module)
runs them with torch: ReLU hidden layers, then an output head:

* ``"tanh"`` — continuous actions ``scale · tanh(z)`` (SAC and DDPG actors);
* ``"argmax"`` — a discrete action ``argmax z`` (the PPO global policy);
* ``"residual"`` — a correction of the prior step the observation carries:
  ``scale · clip(obs[i:i+A] + g · tanh(z), −1, 1)`` with ``i`` =
  ``residual_index`` (the start of the ``dq_hint`` field, the APF step
  normalised by ``scale``) and ``g`` = ``residual_gain``. A zero network
  output is exactly the prior, so a residual actor starts at the prior's
  level (the local SAC layer and its ablations).

A policy's ``meta.decision_hz`` records the decision rate it was trained at
(:attr:`MLPPolicy.decision_hz`; files written before rates were a setting lack it and
were all trained at 25 Hz).

This keeps ``armreflex demo`` and ``armreflex eval`` free of the SB3 training
code, and it is the single definition of the float actor used by the float
backend and the quantiser.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import write_atomic
from armreflex.hw_model.formats import RESIDUAL_GAIN_MAX

POLICY_FORMAT_VERSION = 1
HEADS = ("tanh", "argmax", "linear", "residual")
TRAINED_HZ_DEFAULT = 25.0
"""The decision rate of a policy whose ``meta`` records none, Hz (every model trained
before the rate was a setting ran at 25 Hz)."""


class PolicyFileError(ValueError):
    """A policy file is missing, malformed or of the wrong version."""


@dataclass
class MLPPolicy:
    """A float MLP policy.

    Attributes
    ----------
    weights, biases : list of ndarray
        Layer parameters, ``weights[l]`` shaped ``(D_out, D_in)``.
    head : {"tanh", "argmax", "linear", "residual"}
        Output head.
    action_scale : float
        Multiplier of the ``tanh`` and ``residual`` heads (rad for joint steps).
    residual_gain : float
        ``g`` of the residual head, in (0, ``RESIDUAL_GAIN_MAX``] (0 for the other heads).
    residual_index : int
        Start of the prior step in the observation, for the residual head (-1 otherwise).
    meta : dict
        Free-form metadata (observation layout version, source model, the decision
        rate it was trained at as ``decision_hz``, …).
    """

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    head: str = "tanh"
    action_scale: float = 1.0
    meta: dict[str, Any] = field(default_factory=dict)
    residual_gain: float = 0.0
    residual_index: int = -1

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise PolicyFileError(f"policy head {self.head!r} is not one of {HEADS}")
        if self.head == "residual":
            if not (0.0 < float(self.residual_gain) <= RESIDUAL_GAIN_MAX):
                raise PolicyFileError(f"residual_gain={self.residual_gain!r}: must be in "
                                      f"(0, {RESIDUAL_GAIN_MAX}]")
            if not (isinstance(self.residual_index, int) and 0 <= self.residual_index
                    <= self.obs_dim - self.act_dim):
                raise PolicyFileError(f"residual_index={self.residual_index!r}: the prior's "
                                      f"{self.act_dim} values must lie inside the "
                                      f"{self.obs_dim} inputs")
        self._layers: list | None = None  # torch tensors, built on first use

    def _torch_layers(self) -> list:
        # torch is imported here, not at module import: importing the observation and
        # env modules (gymnasium registration) stays light.
        import torch

        if self._layers is None:
            self._layers = [
                (torch.as_tensor(w, dtype=torch.float32), torch.as_tensor(b, dtype=torch.float32))
                for w, b in zip(self.weights, self.biases, strict=True)
            ]
        return self._layers

    @property
    def decision_hz(self) -> float:
        """The decision rate the policy was trained at, Hz (``meta.decision_hz``, else 25)."""
        hz = self.meta.get("decision_hz", TRAINED_HZ_DEFAULT)
        if isinstance(hz, bool) or not isinstance(hz, int | float) or not hz > 0:
            raise PolicyFileError(f"policy meta.decision_hz={hz!r}: must be a rate in Hz > 0")
        return float(hz)

    @property
    def obs_dim(self) -> int:
        """Input size."""
        return int(self.weights[0].shape[1])

    @property
    def act_dim(self) -> int:
        """Output size (number of logits for the argmax head)."""
        return int(self.weights[-1].shape[0])

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """Pre-head output ``z`` for a batch ``(B, D)`` or a single ``(D,)`` observation."""
        import torch

        layers = self._torch_layers()
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
            for i, (w, b) in enumerate(layers):
                x = torch.nn.functional.linear(x, w, b)
                if i < len(layers) - 1:
                    x = torch.relu(x)
            return x.numpy()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Apply the head: scaled tanh action, prior plus residual, argmax index, or raw output."""
        z = self.logits(obs)
        if self.head == "tanh":
            return self.action_scale * np.tanh(z.astype(np.float64))
        if self.head == "residual":
            return self.action_scale * residual_action(obs, np.tanh(z.astype(np.float64)),
                                                       self.residual_gain, self.residual_index)
        if self.head == "argmax":
            return np.argmax(z, axis=-1)
        return z

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy atomically as ``.npz`` with a JSON header."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "format_version": POLICY_FORMAT_VERSION,
            "head": self.head,
            "action_scale": self.action_scale,
            "n_layers": len(self.weights),
            "meta": self.meta,
        }
        if self.head == "residual":
            header.update(residual_gain=self.residual_gain, residual_index=self.residual_index)
        arrays = {"header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"W{i}"] = np.asarray(w, dtype=np.float32)
            arrays[f"b{i}"] = np.asarray(b, dtype=np.float32)
        return write_atomic(path, lambda tmp: np.savez(tmp, **arrays))

    @staticmethod
    def load(path: str | os.PathLike) -> MLPPolicy:
        """Load a policy written by :meth:`save`; raises :class:`PolicyFileError`."""
        path = Path(path)
        if not path.is_file():
            raise PolicyFileError(f"{path}: no such policy file (train it or check the path)")
        try:
            with np.load(path, allow_pickle=False) as z:
                header = json.loads(bytes(z["header"]).decode())
                n = int(header["n_layers"])
                weights = [np.array(z[f"W{i}"]) for i in range(n)]
                biases = [np.array(z[f"b{i}"]) for i in range(n)]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise PolicyFileError(f"{path}: not a policy file ({exc})") from None
        if header.get("format_version") != POLICY_FORMAT_VERSION:
            raise PolicyFileError(
                f"{path}: format_version {header.get('format_version')} "
                f"!= {POLICY_FORMAT_VERSION}"
            )
        for i in range(1, n):
            if weights[i].shape[1] != weights[i - 1].shape[0]:
                raise PolicyFileError(f"{path}: W{i} shape {weights[i].shape} does not chain")
        for i in range(n):
            if biases[i].shape != (weights[i].shape[0],):
                raise PolicyFileError(f"{path}: b{i} shape {biases[i].shape} mismatches W{i}")
            if not (np.all(np.isfinite(weights[i])) and np.all(np.isfinite(biases[i]))):
                raise PolicyFileError(f"{path}: layer {i} holds NaN or Inf")
        try:
            policy = MLPPolicy(
                weights, biases, header["head"], float(header["action_scale"]),
                header.get("meta", {}), float(header.get("residual_gain", 0.0)),
                int(header.get("residual_index", -1)),
            )
            _ = policy.decision_hz  # a bad recorded rate is refused here, with the path
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise PolicyFileError(f"{path}: {exc}") from None
        return policy


def residual_action(obs: np.ndarray, net: np.ndarray, gain: float, index: int) -> np.ndarray:
    """The residual head in normalised units: ``clip(obs[i:i+A] + g · net, −1, 1)``.

    Parameters
    ----------
    obs : ndarray (..., D)
        Observations; ``obs[..., index:index+A]`` is the prior step, normalised.
    net : ndarray (..., A)
        The network's bounded output (``tanh(z)``, or the SAC action in [-1, 1]).
    gain : float
        Residual gain ``g``.
    index : int
        Start of the prior in the observation.

    Returns
    -------
    ndarray (..., A), float64
        The action in [-1, 1]; the caller multiplies by the action scale.
    """
    net = np.asarray(net, dtype=np.float64)
    a = net.shape[-1]
    prior = np.asarray(obs, dtype=np.float64)[..., index:index + a]
    return np.clip(prior + gain * net, -1.0, 1.0)

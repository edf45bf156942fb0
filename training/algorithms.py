"""The stable-baselines3 algorithms ``cplx-marl train --algo`` accepts, by name.

Its own module so that loading a run (:mod:`.policies`) and training (:mod:`.train`) both
read it without importing each other.
"""

from __future__ import annotations

from stable_baselines3 import PPO, SAC, TD3

#: ``"mappo"`` is SB3's PPO with :class:`~cplx_marl.training.mappo.MAPPOPolicy`; an ``"es"``
#: run (:mod:`cplx_marl.training.es`) saves its gain policy in a PPO model file.
ALGORITHMS = {"ppo": PPO, "sac": SAC, "td3": TD3, "mappo": PPO, "es": PPO}

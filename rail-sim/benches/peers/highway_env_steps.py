"""Steps per second of highway-env on the configuration set below, to quote
beside rail-sim's own figure measured in the same run.

    python3 -m venv venv && venv/bin/pip install highway-env
    venv/bin/python rail-sim/benches/peers/highway_env_steps.py [STEPS]
"""
import sys
import time

import gymnasium as gym
import highway_env  # noqa: F401  (registers the envs)

STEPS = int(sys.argv[1]) if len(sys.argv) > 1 else 600


def measure(name, extra):
    cfg = {
        "vehicles_count": 20,
        "observation": {"type": "LidarObservation", "cells": 72, "maximum_range": 60},
        "action": {"type": "ContinuousAction"},
        **extra,
    }
    env = gym.make(name, config=cfg)
    env.reset(seed=0)
    n = 0
    t = time.perf_counter()
    while n < STEPS:
        _, _, term, trunc, _ = env.step(env.action_space.sample() * 0.0)
        n += 1
        if term or trunc:
            env.reset(seed=n)
    dt = time.perf_counter() - t
    print(f"{name} {extra}: {STEPS / dt:.1f} steps/s")


measure("highway-v0", {})
measure("highway-fast-v0", {})
measure("highway-fast-v0", {"simulation_frequency": 5, "policy_frequency": 5})

"""Stable-Baselines3's PPO on Pendulum-v1 with rl-baselines3-zoo's hyperparameters, the
peer of `rail pendulum --algo ppo`.

    python ppo_pendulum.py SEED [--no-sde] [--steps N]

Run in a scratch virtual environment (`pip install stable-baselines3 gymnasium torch`),
never in the repository. Prints one JSON line: the seed, whether gSDE was on, the mean and
std of 10 deterministic evaluation episodes, and the training wall time. `--no-sde`
replaces the zoo's gSDE exploration (which rail-train does not implement) with SB3's
plain diagonal Gaussian, the policy rail-train's PPO has.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("seed", type=int)
    ap.add_argument("--no-sde", action="store_true")
    ap.add_argument("--steps", type=int, default=100_000)
    a = ap.parse_args()
    torch.set_num_threads(1)
    env = make_vec_env("Pendulum-v1", n_envs=4, seed=a.seed)
    sde = not a.no_sde
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=1024,
        gae_lambda=0.95,
        gamma=0.9,
        n_epochs=10,
        ent_coef=0.0,
        learning_rate=1e-3,
        clip_range=0.2,
        use_sde=sde,
        sde_sample_freq=4 if sde else -1,
        seed=a.seed,
        device="cpu",
    )
    t0 = time.time()
    model.learn(total_timesteps=a.steps)
    wall = time.time() - t0
    ev = gym.make("Pendulum-v1")
    returns = []
    for k in range(10):
        obs, _ = ev.reset(seed=10_000 + a.seed * 100 + k)
        done, total = False, 0.0
        while not done:
            act, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = ev.step(act)
            total += float(r)
            done = term or trunc
        returns.append(total)
    print(json.dumps({
        "seed": a.seed,
        "gsde": sde,
        "eval_mean_return": float(np.mean(returns)),
        "eval_std_return": float(np.std(returns)),
        "train_wall_s": wall,
    }))


if __name__ == "__main__":
    main()

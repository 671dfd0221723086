"""Random search for a linear pursuer on the Gymnasium view (pe_mujoco/PursuerChase-v0).

The policy u = clip(k1 * delta + k2 * delta_rate) is scored by its return against the classical
evader from seeded random starts; the best gains found are printed.

    python experiments/gym_random_search.py --iterations 30 --episodes 3 --mode kinematic
"""
import argparse

import gymnasium as gym
import numpy as np

import pe_mujoco.gym  # noqa: F401  (registers the environments)


def episode_return(env, gains, seed):
    observation, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        action = np.clip([gains[0] * observation[0] + gains[1] * observation[1]], -0.5, 0.5)
        observation, reward, terminated, truncated, _ = env.step(action)
        total += reward
        done = terminated or truncated
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--mode", default="kinematic")
    parser.add_argument("--time-limit", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    env = gym.make("pe_mujoco/PursuerChase-v0", mode=args.mode, time_limit=args.time_limit)
    best_gains, best = None, -np.inf
    for _ in range(args.iterations):
        gains = rng.uniform(-2, 4, 2)
        score = np.mean([episode_return(env, gains, args.seed + k) for k in range(args.episodes)])
        if score > best:
            best_gains, best = gains, score
    env.close()
    print(f"best gains k1={best_gains[0]:.2f} k2={best_gains[1]:.2f}: mean return {best:.2f} over {args.episodes} episodes")


if __name__ == "__main__":
    main()

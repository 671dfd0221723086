"""Independent tabular Q-learning for both robots on the PettingZoo view, with the paper's
state grid (delta, delta_rate clipped to [-1, 1] by 0.2) and steering by 0.1.

    python experiments/pettingzoo_tabular_q.py --episodes 20 --mode kinematic
"""
import argparse

import numpy as np

from pe_mujoco.pettingzoo import EVADER_NAME, PURSUER_NAME, parallel_env


def state(observation):
    i, j = (np.clip(observation[:2], -1, 1) + 1) / 0.2
    return int(round(i)) * 11 + int(round(j))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--mode", default="kinematic")
    parser.add_argument("--time-limit", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    env = parallel_env(mode=args.mode, time_limit=args.time_limit)
    actions = {agent: np.round(np.arange(-env.action_space(agent).high[0], env.action_space(agent).high[0] + 1e-9, 0.1), 10)
               for agent in env.possible_agents}
    q = {agent: np.zeros((121, len(actions[agent]))) for agent in env.possible_agents}
    captures = 0
    for episode in range(args.episodes):
        observations, _ = env.reset(seed=args.seed + episode)
        epsilon, alpha = 0.2 * (1 - episode / args.episodes), 1.0 / (episode + 1)
        while env.agents:
            states = {a: state(observations[a]) for a in env.agents}
            chosen = {a: (rng.integers(len(actions[a])) if rng.random() < epsilon else int(np.argmax(q[a][states[a]])))
                      for a in env.agents}
            observations, rewards, terminations, truncations, _ = env.step({a: [actions[a][chosen[a]]] for a in chosen})
            for a in chosen:
                target = rewards[a] + (0.0 if terminations[a] else 0.8 * q[a][state(observations[a])].max())
                q[a][states[a], chosen[a]] += alpha * (target - q[a][states[a], chosen[a]])
            captures += any(terminations.values())
    env.close()
    print(f"{args.episodes} episodes, {captures} captures; ||Q||_1 pursuer {np.abs(q[PURSUER_NAME]).sum():.1f}, "
          f"evader {np.abs(q[EVADER_NAME]).sum():.1f}")


if __name__ == "__main__":
    main()

"""A deep-RL baseline beside the paper's learners: PPO (Stable-Baselines3) with VecNormalize and
vector environments, for the pursuer against the classical evader or for the evader against the
classical pursuer, in either mode. Saves a policy file of kind "sb3" that `play` and `compare` load.

    pip install -e ".[rl]"
    python experiments/sb3_ppo.py --learner pursuer --mode kinematic --eval-mode kinematic physics \
        --out runs/sb3/ppo_pursuer.json --compare classical runs/paper/policies/qlbgfc_pursuer.json
    python experiments/sb3_ppo.py --learner evader --mode physics --envs 1024 --n-steps 16 --out runs/sb3/ppo_evader.json

The games run as one BatchedGame (`--vec batched`, the default: pe_mujoco.vector.SB3VecEnv, B chases
stepped as arrays); `--vec dummy` and `--vec subproc` run B copies of the single Gymnasium env in
SB3's DummyVecEnv / SubprocVecEnv instead (the same games from the same seeds, stepped one at a time).
Every input (the opponent, the --compare policies, the --out folder) is checked before training.

It checks that the saved file acts as `model.predict(..., deterministic=True)`, then scores the
saved file, loaded as `play` loads it, on held-out random starts (reset seeds EVAL_SEED + i, never
met in training): the capture rate and mean capture time (pursuer), or the escape rate (evader).

The defaults (gamma 0.95, learning rate 1e-3, 4 x 1024-step rollouts, gSDE exploration, 120k
steps) are what made PPO capture at all: with SB3's defaults (gamma 0.99, white Gaussian noise of
std 1 in normalised units, i.e. +-0.5 rad of the pursuer's +-0.5 rad steering, every 0.1 s) the
deterministic policy learns to aim off the evader by 0.1-0.5 rad and circles it at 0.2-0.7 m,
never inside the 0.1 m capture radius: eq. (8)'s closing-speed reward changes by under 1 % for
such an offset, and a near miss costs less than one reward unit.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

VEC_KINDS = ("batched", "dummy", "subproc")


def check_inputs(args, role: int, game) -> list[int]:
    """Every input used after training, checked before it (a SystemExit naming the bad one); returns
    the hidden layer sizes of --net."""
    from pe_mujoco.control.policy_files import load_policy
    from pe_mujoco.core.errors import UserError
    if args.timesteps < 1 or args.envs < 1 or args.eval_starts < 1:
        raise SystemExit("--timesteps, --envs and --eval-starts must be >= 1")
    try:
        args.eval_at = sorted({int(steps) for steps in args.eval_at.split(",") if steps}) if args.eval_at else []
    except ValueError:
        raise SystemExit(f"--eval-at must be comma-separated step counts such as 60000,120000, got {args.eval_at!r}") from None
    if any(not 0 < steps < args.timesteps for steps in args.eval_at):
        raise SystemExit(f"--eval-at: every step count must be > 0 and below --timesteps {args.timesteps}, got {args.eval_at}")
    if args.results is not None and Path(args.results).is_dir():
        raise SystemExit(f"--results {args.results} is a folder: give the JSON file's path")
    try:
        net = [int(size) for size in args.net.split(",") if size]
    except ValueError:
        raise SystemExit(f"--net must be comma-separated layer sizes such as 64,64, got {args.net!r}") from None
    for flag, spec, spec_role in [("--opponent", args.opponent, 1 - role), *[("--compare", spec, role) for spec in args.compare]]:
        try:
            load_policy(spec, spec_role, game)
        except UserError as error:
            raise SystemExit(f"{flag} {spec}: {error}") from None
    out = Path(args.out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise SystemExit(f"--out {args.out}: cannot make its folder ({error})") from None
    if out.is_dir():
        raise SystemExit(f"--out {args.out} is a folder: give the policy file's path, e.g. {out / 'ppo_policy.json'}")
    return net


def make_vec(args, train_time_limit: float):
    """The training VecEnv of --vec, seeded: game i starts from reset(seed=SEED + i)."""
    if args.vec == "batched":
        from pe_mujoco.vector import SB3VecEnv
        venv = SB3VecEnv(num_envs=args.envs, learner=args.learner, mode=args.mode, opponent=args.opponent,
                         normalize_actions=True, observation=args.observation, dtype=np.float32,
                         time_limit=train_time_limit)
        venv.seed(args.seed)
        return venv
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
    return make_vec_env(make_env_fn(args.learner, args.mode, args.opponent, train_time_limit, args.seed, args.observation),
                        n_envs=args.envs, seed=args.seed, vec_env_cls=SubprocVecEnv if args.vec == "subproc" else DummyVecEnv)


def make_env_fn(learner: str, mode: str, opponent: str, time_limit: float, seed: int, observation: str = "relative"):
    def make():
        from pe_mujoco.gym import ChaseEnv
        env = ChaseEnv(learner=learner, mode=mode, opponent=opponent, normalize_actions=True,
                       observation=observation, dtype=np.float32, time_limit=time_limit)
        env.reset(seed=seed)
        return env
    return make


def check_export(model, venv, policy, learner: str, mode: str, opponent: str, observation: str, seed: int,
                 plays: int = 200) -> float:
    """Largest |exported action - model.predict(VecNormalize(obs), deterministic=True)| (normalised action
    units) over `plays` observations of a game driven by the exported policy."""
    from pe_mujoco.gym import ChaseEnv
    env = ChaseEnv(learner=learner, mode=mode, opponent=opponent, normalize_actions=True, observation=observation,
                   dtype=np.float32, time_limit=60.0)
    obs, _ = env.reset(seed=seed)
    worst = 0.0
    for _ in range(plays):
        expected, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
        steering = np.asarray(policy(env.env.task.game.observation()), dtype=np.float64)
        worst = max(worst, float(np.max(np.abs(steering / env.limit - expected[0]))))
        obs, _, terminated, truncated, _ = env.step(expected[0])
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return worst


def evaluate(policy, learner: str, mode: str, opponent: str, starts: int, time_limit: float, seed: int) -> dict:
    """Play a policy (the saved file through pe_mujoco's loader, as `play` would) from `starts` held-out
    random starts: the training environments' game (same task, opponent and start distribution)."""
    from pe_mujoco.gym import ChaseEnv
    env = ChaseEnv(learner=learner, mode=mode, opponent=opponent, normalize_actions=True, observation="relative",
                   dtype=np.float32, time_limit=time_limit)
    captures, times, closest = 0, [], []
    for episode in range(starts):
        env.reset(seed=seed + episode)
        done, nearest = False, np.inf
        while not done:
            steering = policy(env.env.task.game.observation())      # rad, as play/compare drive it
            _, _, terminated, truncated, info = env.step(np.asarray(steering) / env.limit)
            nearest = min(nearest, float(env.env.task.game.distance[0]))
            done = terminated or truncated
        if terminated:
            captures += 1
            times.append(info["time"])
        else:
            closest.append(nearest)
    env.close()
    return {"starts": starts, "captures": captures, "capture_rate": captures / starts,
            "mean_capture_time_s": float(np.mean(times)) if times else None,
            "median_closest_approach_m": float(np.median(closest)) if closest else None}


def held_out(policy, args) -> dict:
    """{mode: score} of a policy on the held-out starts in every --eval-mode."""
    return {mode: evaluate(policy, args.learner, mode, args.opponent, args.eval_starts, args.time_limit,
                           seed=args.eval_seed) for mode in args.eval_mode or [args.mode]}


def checkpoint_callback(args, game, role: int, venv, log: list):
    """An SB3 callback that, at the first rollout after training has passed each --eval-at step count, saves
    the policy as it is then (beside --out, "<stem>_<steps>.json"), loads it as `play` would and scores it on
    the held-out starts: the policy a run of `--timesteps` that count ends with (PPO stops after the update
    that passes it), and training goes on from there as it would have without the scoring."""
    from stable_baselines3.common.callbacks import BaseCallback

    from pe_mujoco.control.policy_files import load_policy, save_sb3_policy
    out = Path(args.out)

    class Checkpoints(BaseCallback):
        def __init__(self):
            super().__init__()
            self.pending, self.start = list(args.eval_at), time.perf_counter()   # reset as training starts

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()

        def _on_rollout_start(self) -> None:
            passed = [steps for steps in self.pending if steps <= self.num_timesteps]
            if passed:
                self.pending = self.pending[len(passed):]
                seconds = time.perf_counter() - self.start
                path = save_sb3_policy(out.with_name(f"{out.stem}_{self.num_timesteps}.json"), role, self.model, game,
                                       observation=args.observation, normalize_actions=True, vec_normalize=venv,
                                       technique="ppo")
                scores = held_out(load_policy(str(path), role, game), args)
                log.append({"steps": self.num_timesteps, "learning_time_s": seconds, "held_out": scores})
                for mode, score in scores.items():
                    report(f"at {self.num_timesteps} steps ({seconds:.0f} s), held-out ({mode}): ppo", score, args.learner)
                self.start += time.perf_counter() - self.start - seconds     # evaluation is not training time

        def _on_step(self) -> bool:
            return True
    return Checkpoints()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--learner", choices=["pursuer", "evader"], default="pursuer")
    parser.add_argument("--mode", choices=["kinematic", "physics"], default="kinematic")
    parser.add_argument("--opponent", default="classical", help="the other robot: classical, sharp-turn or a policy file")
    parser.add_argument("--timesteps", type=int, default=120_000)
    parser.add_argument("--envs", type=int, default=4, help="vector environments")
    parser.add_argument("--vec", choices=VEC_KINDS, default="batched",
                        help="batched: the B games as one BatchedGame (pe_mujoco.vector.SB3VecEnv); dummy / subproc: "
                             "B single envs in SB3's DummyVecEnv / SubprocVecEnv")
    parser.add_argument("--subproc", action="store_true", help="the same as --vec subproc")
    parser.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length per environment")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--n-epochs", type=int, default=10)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--gae-lambda", type=float, default=0.95)
    parser.add_argument("--learning-rate", type=float, default=1e-3)
    parser.add_argument("--ent-coef", type=float, default=0.0)
    parser.add_argument("--log-std-init", type=float, default=0.0, help="initial log std of the exploration noise")
    parser.add_argument("--use-sde", action=argparse.BooleanOptionalAction, default=True,
                        help="generalised state-dependent exploration, its noise held SDE_SAMPLE_FREQ periods "
                             "(--no-use-sde: white Gaussian noise every period)")
    parser.add_argument("--sde-sample-freq", type=int, default=4)
    parser.add_argument("--net", default="64,64", help="hidden layer sizes of the actor and the critic")
    parser.add_argument("--observation", choices=["relative", "absolute"], default="relative")
    parser.add_argument("--time-limit", type=float, default=30.0, help="episode length in s (training and evaluation)")
    parser.add_argument("--train-time-limit", type=float, default=None, help="training episode length in s (default --time-limit)")
    parser.add_argument("--eval-mode", choices=["kinematic", "physics"], nargs="+", default=None,
                        help="modes to evaluate the saved policy in (default: --mode)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-starts", type=int, default=40, help="held-out random starts to score the policy on")
    parser.add_argument("--eval-seed", type=int, default=10_000,
                        help="held-out start i is the random start of reset(seed=EVAL_SEED + i), "
                             "the same for every training seed")
    parser.add_argument("--out", default="runs/sb3/ppo_policy.json", help="the policy file (kind sb3) to write")
    parser.add_argument("--eval-at", default="", metavar="STEPS",
                        help="also score the policy on the held-out starts as training passes these step counts "
                             "(comma-separated, each below --timesteps; saved beside --out as <stem>_<steps>.json)")
    parser.add_argument("--results", default=None, metavar="JSON",
                        help="write the arguments and every held-out score (each --eval-at checkpoint, the end, "
                             "the --compare policies) to this JSON file")
    parser.add_argument("--compare", nargs="*", default=["classical"], metavar="POLICY",
                        help="policies for the learner's robot scored on the same held-out starts (names or files)")
    args = parser.parse_args(argv)
    if args.subproc:
        args.vec = "subproc"
    from pe_mujoco.core.config import ROLES, GameConfig
    role = ROLES.index(args.learner)
    game = GameConfig()                  # the game the environments run (no overrides here)
    net = check_inputs(args, role, game)  # before anything slow: a bad input never costs a training run
    try:
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize
    except ImportError:
        print("this example needs the [rl] extra: pip install -e \".[rl]\" (stable-baselines3 and torch)", file=sys.stderr)
        return 2
    from pe_mujoco.control.policy_files import save_sb3_policy
    train_time_limit = args.time_limit if args.train_time_limit is None else args.train_time_limit
    venv = VecNormalize(make_vec(args, train_time_limit), norm_obs=True, norm_reward=True, gamma=args.gamma)
    model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
                gamma=args.gamma, gae_lambda=args.gae_lambda, learning_rate=args.learning_rate, ent_coef=args.ent_coef,
                use_sde=args.use_sde, sde_sample_freq=args.sde_sample_freq if args.use_sde else -1,
                policy_kwargs={"log_std_init": args.log_std_init, "net_arch": {"pi": net, "vf": net}},
                seed=args.seed, verbose=0, device="cpu")
    checkpoints: list[dict] = []
    start = time.perf_counter()
    callback = checkpoint_callback(args, game, role, venv, checkpoints) if args.eval_at else None
    model.learn(total_timesteps=args.timesteps, callback=callback)
    # the callback's clock started with this one's and skips its own evaluations
    learning_time = time.perf_counter() - (start if callback is None else callback.start)
    out = save_sb3_policy(Path(args.out), role, model, game, observation=args.observation, normalize_actions=True,
                          vec_normalize=venv, technique="ppo")
    std = float(np.exp(model.policy.log_std.detach().cpu().numpy()).mean())
    print(f"trained PPO for the {args.learner} ({args.mode}, {args.envs} games, --vec {args.vec}) for {args.timesteps} "
          f"steps in {learning_time:.1f} s "
          f"(final {'gSDE ' if args.use_sde else ''}exp(log_std) {std:.3f}); saved {out}")

    from pe_mujoco.control.policy_files import load_policy
    policy = load_policy(str(out), role, game)            # the saved file, as `play --pursuer FILE` plays it
    worst = check_export(model, venv, policy, args.learner, args.mode, args.opponent, args.observation, seed=99)
    venv.close()
    print(f"export check: saved policy vs model.predict(deterministic=True), max |difference| {worst:.1e}")
    final = held_out(policy, args)
    checkpoints.append({"steps": args.timesteps, "learning_time_s": learning_time, "held_out": final})
    compared = {}
    for mode, score in final.items():
        label = f"held-out ({mode}, {args.eval_starts} random starts, opponent {args.opponent})"
        report(f"{label}: ppo", score, args.learner)
        for spec in args.compare:
            other = evaluate(load_policy(spec, role, game), args.learner, mode, args.opponent, args.eval_starts,
                             args.time_limit, seed=args.eval_seed)
            compared.setdefault(mode, {})[spec] = other
            report(f"  same starts: {Path(spec).stem}", other, args.learner)
    if args.results is not None:
        from pe_mujoco.core.files import write_json
        write_json(Path(args.results), {"arguments": dict(vars(args)), "policy": str(out),
                                         "checkpoints": checkpoints, "compare": compared})
        print(f"results: {args.results}")
    return 0


def report(label: str, score: dict, learner: str) -> None:
    rate, mean = score["capture_rate"], score["mean_capture_time_s"]
    if learner == "pursuer":
        closest = score["median_closest_approach_m"]
        print(f"{label}: captured {score['captures']}/{score['starts']} ({100 * rate:.0f}%), "
              f"mean capture time {'-' if mean is None else f'{mean:.2f} s'}"
              + ("" if closest is None else f"; the others' median closest approach {closest:.2f} m"))
    else:
        print(f"{label}: escaped {score['starts'] - score['captures']}/{score['starts']} ({100 * (1 - rate):.0f}%)")


if __name__ == "__main__":
    raise SystemExit(main())

"""Train stable-baselines3 agents that choose sampling formations (console script
``vortex-gym-train``, also ``python -m vortex_gym.train``).

The agents train on the native Rust batch through :class:`vortex_gym.sb3.VortexVecEnv` (CPU),
are evaluated periodically on held-out seeds, and everything needed to reproduce and reuse a
run is written beside the model::

    vortex-gym-train --algo ppo --scenario hard --total-timesteps 60000 --out models/ppo_hard

    models/ppo_hard/
        model.zip            the final model (``PPO.load``)
        best_model.zip       the best model on the held-out evaluation seeds
        vecnormalize.pkl     the observation/reward normalisation (only with --vecnormalize)
        run.json             the exact command, settings, budget, seed, versions, wall time,
                             and the evaluation curve
        progress.csv         SB3's training log (TensorBoard too, when installed)
        checkpoints/         periodic checkpoints

Defaults, chosen for this task: one decision (one step) is 50 s of flight and an episode is 8
decisions, so a rollout of ``n_steps = 64`` per env holds 8 whole episodes per env and
``gamma = 0.95`` sees past the end of an episode (the reward is dense, every decision is
scored); the MLP is small (64 × 64): the observation is 33 numbers. SAC/TD3 start learning
after 1000 decisions (125 episodes of exploration).

Observation and action options: ``--observation dict`` adds the 1-D marginal posteriors to the
observation (the posterior is the belief state; SB3's ``MultiInputPolicy``, or
``MultiInputLstmPolicy`` for ``recurrent_ppo``); ``--turn agent`` lets the agent also pick the
turning direction (the sign of ``ω₀``: a third action component, ``action.turn = "agent"``).
``--algo recurrent_ppo`` (sb3-contrib's RecurrentPPO, an LSTM policy) carries its LSTM state
through every evaluation (``AgentPolicy.predict`` passes ``state`` and ``episode_start``).
Both options are saved in ``run.json`` and :meth:`AgentPolicy.load` rebuilds matching envs
(:attr:`AgentPolicy.env_kwargs`).

Warm start: ``--warm-start SPEC`` clones a classical policy (e.g. ``bayes:adaptive``) into
the policy network before RL (:func:`warm_start`: maximum likelihood on its actions over
``--warm-start-episodes`` episodes), so PPO starts from the classical policy's behaviour
instead of from random actions; its wall time is counted in the run's ``wall_s``.

Held-out evaluation: every ``--eval-freq`` decisions the current policy flies
``--eval-episodes`` episodes seeded ``EVAL_SEED_BASE + k`` (disjoint from training seeds,
which start at ``--seed``; each env of the training batch continues its own stream), and the
mission-mean normalised error (the mean of ``info["estimate_error"]`` after each decision) is
logged as ``eval/mission_mean_error`` beside ``eval/mean_reward``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ALGOS",
    "EVAL_SEED_BASE",
    "WARM_START_SEED_BASE",
    "AgentPolicy",
    "env_options",
    "main",
    "make_env",
    "parse_args",
    "policy_name",
    "train",
    "warm_start",
]

#: The algorithms offered: name → (module, class).
ALGOS = {
    "ppo": ("stable_baselines3", "PPO"),
    "a2c": ("stable_baselines3", "A2C"),
    "sac": ("stable_baselines3", "SAC"),
    "td3": ("stable_baselines3", "TD3"),
    "recurrent_ppo": ("sb3_contrib", "RecurrentPPO"),
}

#: First seed of the held-out evaluation episodes (training seeds are small integers).
EVAL_SEED_BASE = 1_000_000


def policy_name(algo: str, observation: str) -> str:
    """The SB3 policy class name for ``algo`` and the observation option: ``MlpPolicy`` /
    ``MultiInputPolicy`` (dict observations), ``MlpLstmPolicy`` / ``MultiInputLstmPolicy``
    for ``recurrent_ppo``."""
    if algo == "recurrent_ppo":
        return "MultiInputLstmPolicy" if observation == "dict" else "MlpLstmPolicy"
    return "MultiInputPolicy" if observation == "dict" else "MlpPolicy"


def env_options(observation: str = "vector", turn: str = "fixed", env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env keyword arguments of a run: ``env_kwargs`` with the observation option and
    ``action.turn`` merged in (``action`` is merged key by key, so other bounds stay)."""
    out = dict(env_kwargs or {})
    if observation != "vector":
        out["observation"] = observation
    if turn != "fixed":
        out["action"] = {**dict(out.get("action") or {}), "turn": turn}
    return out


def _algo_class(name: str) -> Any:
    import importlib

    module, cls = ALGOS[name]
    return getattr(importlib.import_module(module), cls)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(prog="vortex-gym-train", description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=sorted(ALGOS), default="ppo", help="SB3 / sb3-contrib algorithm (default ppo)")
    p.add_argument("--total-timesteps", type=int, default=60_000, help="decisions to train on (default 60000)")
    p.add_argument("--num-envs", type=int, default=4, help="envs in the Rust batch (default 4 = 2 x cores)")
    p.add_argument("--threads", type=int, default=0, help="Rust threads (default 0: one per core)")
    p.add_argument("--scenario", default="hard", help="paper, random, hard or adaptive (default hard)")
    p.add_argument("--reward", default="estimate_error", help="estimate_error, unobservability or information_gain")
    p.add_argument("--env-kwargs", default="{}", help="JSON object of further EnvConfig fields")
    p.add_argument("--observation", "--obs", choices=["vector", "dict"], default="vector",
                   help="vector (default) or dict: the vector and the 1-D marginal posteriors (MultiInputPolicy)")  # fmt: skip
    p.add_argument("--turn", choices=["fixed", "agent"], default="fixed",
                   help="who picks the turning direction (sign of omega_0): fixed (control.direction, default) or agent")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of the model and of the training envs (env i: seed + i)")
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--n-steps", type=int, default=64, help="PPO/A2C rollout length per env (default 64 = 8 episodes)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--net", default="64,64", help="hidden layer sizes of policy and value nets")
    p.add_argument("--lstm-hidden", type=int, default=64,
                   help="recurrent_ppo: LSTM hidden size (default 64, the MLP's width; sb3-contrib's 256 is 16x the weights)")  # fmt: skip
    p.add_argument(
        "--vecnormalize",
        choices=["none", "obs", "reward", "both"],
        default="none",
        help="VecNormalize: the observation is already scaled to [-5, 5], so off by default",
    )
    p.add_argument("--eval-freq", type=int, default=5_000, help="decisions between held-out evaluations (0: none)")
    p.add_argument("--eval-episodes", type=int, default=16)
    p.add_argument("--checkpoint-freq", type=int, default=20_000, help="decisions between checkpoints (0: none)")
    p.add_argument("--warm-start", default=None, metavar="SPEC",
                   help="before RL, clone this classical policy (a baselines spec, e.g. bayes:adaptive) into the policy "
                        "net by maximum likelihood on its actions (ppo/a2c, vector observation; see warm_start)")  # fmt: skip
    p.add_argument("--warm-start-episodes", type=int, default=64, help="episodes of the cloned policy (default 64)")
    p.add_argument("--warm-start-epochs", type=int, default=40, help="passes over the cloned data (default 40)")
    p.add_argument("--max-wall-s", type=float, default=None,
                   help="stop training after this many seconds (the decisions trained are in run.json's budget)")  # fmt: skip
    p.add_argument("--out", default=None, help="output folder (default models/<algo>_<scenario>_<seed>)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="SB3's progress bar (default: when stderr is a terminal)")  # fmt: skip
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads (1: deterministic, leaves cores to Rust)")
    args = p.parse_args(argv)
    if args.total_timesteps <= 0 or args.num_envs <= 0:
        p.error("--total-timesteps and --num-envs must be positive")
    if args.out is None:
        args.out = f"models/{args.algo}_{args.scenario}_{args.seed}"
    if args.warm_start and (args.algo not in ("ppo", "a2c") or args.observation != "vector" or args.vecnormalize != "none"):
        p.error("--warm-start needs --algo ppo or a2c, the vector observation and no --vecnormalize")
    return args


#: First seed of the warm start's episodes (disjoint from training, evaluation and the benchmark).
WARM_START_SEED_BASE = 500_000


def warm_start(model: Any, venv: Any, spec: str, episodes: int, epochs: int, batch_size: int = 64) -> dict[str, Any]:
    """Behaviour cloning of the classical policy ``spec`` (``vortex_gym.baselines``' Rust
    policies, e.g. ``bayes:adaptive``) into ``model``'s policy network before RL: the policy
    flies ``episodes`` episodes in ``venv`` (seeds ``WARM_START_SEED_BASE + k``), and the
    Gaussian policy's mean and log standard deviation are fitted by maximum likelihood on its
    (observation, action) pairs (Adam, lr 1e-3, ``epochs`` passes). The log standard deviation
    is then floored at ln 0.2, so the RL phase still explores around the cloned actions.
    Returns what was done (for ``run.json``)."""
    import torch

    from . import _core
    from .baselines import BaselinePolicy

    t0 = time.perf_counter()
    teacher = BaselinePolicy(venv, _core.Policy.parse(spec), spec)
    n = venv.num_envs
    xs, ys = [], []
    finished = 0
    venv.seed(WARM_START_SEED_BASE)
    obs = venv.reset()
    while finished < episodes:
        actions, _ = teacher.predict(obs)
        xs.append(np.array(obs, dtype=np.float32))
        ys.append(np.array(actions, dtype=np.float32))
        obs, _, dones, _ = venv.step(actions)
        finished += int(np.sum(dones))
    x = torch.as_tensor(np.concatenate(xs))
    y = torch.as_tensor(np.concatenate(ys))
    policy = model.policy
    optimiser = torch.optim.Adam(policy.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(epochs):
        order = torch.randperm(len(x), generator=gen)
        total = 0.0
        for k in range(0, len(x), batch_size):
            idx = order[k : k + batch_size]
            loss = -policy.get_distribution(x[idx]).log_prob(y[idx]).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(idx)
        losses.append(total / len(x))
    with torch.no_grad():
        policy.log_std.clamp_(min=float(np.log(0.2)))
    return {"policy": spec, "episodes": finished, "pairs": int(len(x)), "epochs": epochs, "envs": n,
            "final_nll": losses[-1], "first_nll": losses[0], "seed_base": WARM_START_SEED_BASE,
            "wall_s": time.perf_counter() - t0}  # fmt: skip


def make_env(scenario: str, num_envs: int, reward: str, threads: int = 0, **kwargs: Any) -> Any:
    """A monitored SB3 ``VecEnv`` of ``num_envs`` envs of ``scenario`` over the Rust batch."""
    from stable_baselines3.common.vec_env import VecMonitor

    from .sb3 import VortexVecEnv

    return VecMonitor(VortexVecEnv(num_envs=num_envs, scenario=scenario, threads=threads, reward=reward, **kwargs))


def _normalise(obs: Any, obs_rms: Any, clip: float, eps: float) -> Any:
    """VecNormalize's observation normalisation of ``obs`` (an array, or a dict whose keys
    in ``obs_rms`` are normalised)."""
    if isinstance(obs, dict):
        return {k: _normalise(v, obs_rms[k], clip, eps) if k in obs_rms else v for k, v in obs.items()}
    out = np.clip((obs - obs_rms.mean) / np.sqrt(obs_rms.var + eps), -clip, clip)
    return out.astype(np.float32)


def mission_mean_errors(policy: Any, venv: Any, seeds: list[int]) -> np.ndarray:
    """The mission-mean normalised error of ``policy`` on one episode per seed: the mean of
    ``info["estimate_error"]`` after each decision. ``venv`` has ``len(seeds)`` envs."""
    if not _consecutive(seeds) or len(seeds) != venv.num_envs:
        raise ValueError("evaluation seeds must be num_envs consecutive seeds (env i gets seeds[0] + i)")
    venv.seed(seeds[0])
    obs = venv.reset()
    n = venv.num_envs
    sums, counts, done = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
    state, starts = None, np.ones(n, dtype=bool)
    while not done.all():
        actions, state = policy.predict(obs, state=state, episode_start=starts, deterministic=True)
        obs, _, dones, infos = venv.step(actions)
        for i, info in enumerate(infos):
            if not done[i]:
                sums[i] += info["estimate_error"]
                counts[i] += 1
        done |= dones
        starts = dones
    return sums / counts


def _version(module: str) -> str | None:
    try:
        return str(__import__(module).__version__)
    except ImportError:
        return None


def _consecutive(seeds: list[int]) -> bool:
    return all(b == a + 1 for a, b in zip(seeds, seeds[1:]))


class AgentPolicy:
    """A trained SB3 model as a policy with SB3's ``predict`` signature, applying the
    run's saved observation normalisation (if any), so the benchmark runs agents and
    baselines alike. ``AgentPolicy.load(folder)`` reads ``model.zip`` (or ``best_model.zip``
    with ``best=True``), ``vecnormalize.pkl`` and ``run.json``. A recurrent model's LSTM
    state is the ``state`` passed in and returned (reset where ``episode_start`` is set).

    ``env_kwargs``: the env options the agent's spaces need (``observation``,
    ``action={"turn": ...}``; empty for the defaults), to merge into the keyword arguments
    of the envs it is evaluated in (with :func:`env_options`' key-by-key ``action`` merge)."""

    def __init__(
        self,
        model: Any,
        obs_rms: Any = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        name: str = "agent",
        env_kwargs: dict[str, Any] | None = None,
    ):
        self.model, self.obs_rms, self.clip_obs, self.epsilon, self.name = model, obs_rms, clip_obs, epsilon, name
        self.env_kwargs = dict(env_kwargs or {})

    @classmethod
    def load(cls, folder: str | os.PathLike, best: bool = False, name: str | None = None) -> AgentPolicy:
        import pickle

        folder = Path(folder)
        run = json.loads((folder / "run.json").read_text())
        model = _algo_class(run["settings"]["algo"]).load(folder / ("best_model.zip" if best else "model.zip"), device="cpu")
        obs_rms, clip, eps = None, 10.0, 1e-8
        norm = folder / "vecnormalize.pkl"
        if norm.exists():
            with norm.open("rb") as f:
                vn = pickle.load(f)
            if vn.norm_obs:
                obs_rms, clip, eps = vn.obs_rms, vn.clip_obs, vn.epsilon
        s = run["settings"]
        kwargs = env_options(s.get("observation", "vector"), s.get("turn", "fixed"))
        return cls(model, obs_rms, clip, eps, name or folder.name, kwargs)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        if isinstance(observation, dict):
            obs: Any = {k: np.asarray(v, dtype=np.float32) for k, v in observation.items()}
        else:
            obs = np.asarray(observation, dtype=np.float32)
        if self.obs_rms is not None:
            obs = _normalise(obs, self.obs_rms, self.clip_obs, self.epsilon)
        actions, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        return np.clip(actions, -1.0, 1.0).astype(np.float32), state


def train(args: argparse.Namespace, argv: list[str] | None = None) -> dict[str, Any]:
    """Trains one agent as ``args`` says; returns the run record (also in ``run.json``)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(args.torch_threads)
    set_random_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = env_options(args.observation, args.turn, json.loads(args.env_kwargs))
    venv = make_env(args.scenario, args.num_envs, args.reward, args.threads, **env_kwargs)
    venv.seed(args.seed)
    if args.vecnormalize != "none":
        venv = VecNormalize(
            venv, norm_obs=args.vecnormalize in ("obs", "both"), norm_reward=args.vecnormalize in ("reward", "both"), gamma=args.gamma
        )
    eval_seeds = list(range(EVAL_SEED_BASE, EVAL_SEED_BASE + args.eval_episodes))
    eval_env = make_env(args.scenario, args.eval_episodes, "estimate_error", args.threads, **env_kwargs) if args.eval_freq else None

    net = [int(x) for x in args.net.split(",") if x]
    cls = _algo_class(args.algo)
    common: dict[str, Any] = dict(gamma=args.gamma, learning_rate=args.learning_rate, seed=args.seed, device="cpu", verbose=0)
    if args.algo in ("ppo", "recurrent_ppo"):
        common.update(n_steps=args.n_steps, batch_size=args.batch_size, policy_kwargs={"net_arch": net})
        if args.algo == "recurrent_ppo":
            common["policy_kwargs"]["lstm_hidden_size"] = args.lstm_hidden
    elif args.algo == "a2c":
        common.update(n_steps=max(1, args.n_steps // 8), policy_kwargs={"net_arch": net})
    else:  # sac, td3
        common.update(batch_size=args.batch_size, learning_starts=1000, policy_kwargs={"net_arch": net})
    model = cls(policy_name(args.algo, args.observation), venv, **common)
    formats = ["csv"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        pass
    model.set_logger(configure(str(out), formats))

    cloned = warm_start(model, venv, args.warm_start, args.warm_start_episodes, args.warm_start_epochs) if args.warm_start else None
    venv.seed(args.seed)

    curve: list[dict[str, float]] = []
    best = {"error": float("inf")}

    class HeldOutEval(BaseCallback):
        """Every ``eval_freq`` decisions: the mission-mean error on the held-out seeds."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = args.eval_freq

        def _on_step(self) -> bool:
            if eval_env is None or self.num_timesteps < self.next_at:
                return True
            self.next_at += args.eval_freq
            agent = AgentPolicy(self.model, getattr(venv, "obs_rms", None) if args.vecnormalize in ("obs", "both") else None)
            errors = mission_mean_errors(agent, eval_env, eval_seeds)
            err = float(errors.mean())
            self.logger.record("eval/mission_mean_error", err)
            curve.append({"timesteps": int(self.num_timesteps), "mission_mean_error": err, "wall_s": time.perf_counter() - t0})
            if err < best["error"]:
                best["error"] = err
                self.model.save(out / "best_model.zip")
            return True

    class WallCap(BaseCallback):
        """Stops training once ``--max-wall-s`` seconds have passed (checked every decision)."""

        def _on_step(self) -> bool:
            return args.max_wall_s is None or time.perf_counter() - t0 < args.max_wall_s

    callbacks: list[Any] = [HeldOutEval(), WallCap()]
    if args.checkpoint_freq:
        callbacks.append(CheckpointCallback(max(1, args.checkpoint_freq // args.num_envs), str(out / "checkpoints"), "model"))
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    # The warm start counts in the wall time (and against --max-wall-s).
    t0 = time.perf_counter() - (cloned["wall_s"] if cloned else 0.0)
    model.learn(total_timesteps=args.total_timesteps, callback=CallbackList(callbacks), progress_bar=progress)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    if isinstance(venv, VecNormalize):
        venv.save(str(out / "vecnormalize.pkl"))
    final = None
    if eval_env is not None:
        agent = AgentPolicy(model, getattr(venv, "obs_rms", None) if args.vecnormalize in ("obs", "both") else None)
        final = float(mission_mean_errors(agent, eval_env, eval_seeds).mean())
        if final < best["error"]:
            best["error"] = final
            model.save(out / "best_model.zip")
    import gymnasium
    import stable_baselines3

    from . import __version__

    record = {
        "command": "vortex-gym-train " + shlex.join(sys.argv[1:] if argv is None else argv),
        "settings": vars(args),
        "budget": {
            "total_timesteps": args.total_timesteps,
            "num_envs": args.num_envs,
            "trained_timesteps": int(model.num_timesteps),
            "max_wall_s": args.max_wall_s,
            "stopped_by_wall_cap": bool(model.num_timesteps < args.total_timesteps),
        },
        "wall_s": wall,
        "warm_start": cloned,
        "eval_seeds": eval_seeds,
        "eval_curve": curve,
        "final_eval_mission_mean_error": final,
        "best_eval_mission_mean_error": None if final is None else best["error"],
        "versions": {
            "vortex_gym": __version__,
            "stable_baselines3": stable_baselines3.__version__,
            "sb3_contrib": _version("sb3_contrib"),
            "torch": torch.__version__,
            "gymnasium": gymnasium.__version__,
            "python": platform.python_version(),
        },
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    (out / "run.json").write_text(json.dumps(record, indent=2))
    venv.close()
    if eval_env is not None:
        eval_env.close()
    return record


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    record = train(args, argv)
    print(
        f"trained {args.algo} on {args.scenario} for {record['budget']['trained_timesteps']} decisions "
        f"(of {args.total_timesteps}) in {record['wall_s']:.0f} s; "
        f"held-out mission-mean error {record['final_eval_mission_mean_error']}; wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Train a stable-baselines3 agent on vortex_gym: the same as ``vortex-gym-train`` (see
``vortex_gym.train`` for the options, defaults and outputs).

    .venv/bin/python examples/train_sb3.py --algo ppo --scenario hard --total-timesteps 60000
"""

from vortex_gym.train import main

if __name__ == "__main__":
    raise SystemExit(main())

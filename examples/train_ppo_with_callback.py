"""Train PPO on a PHIRL reward that is learned while the policy trains.

    python examples/train_ppo_with_callback.py --dataset data.hdf5 --annotations ann.json

Without --dataset it collects a small PointLift dataset and annotates 10% of it first.
"""

from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401  (registers the environments)
from _shared import ENV_ID, SCRATCH, demonstrations_and_trainer, options
from phirl_gym.callbacks import PPOPHIRLCallback
from phirl_gym.wrappers import PHIRLVecReward


def main() -> None:
    args = options()
    demos, trainer = demonstrations_and_trainer(args)
    env = PHIRLVecReward(make_vec_env(ENV_ID, n_envs=4, seed=0), trainer)  # one Rust call per step
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=256, seed=0)
    callback = PPOPHIRLCallback(trainer, demos.expert)  # one PHIRL round per rollout, then relabel it
    model.learn(args.timesteps, callback=callback)
    last = callback.history[-1]
    print(f"{len(callback.history)} PHIRL rounds; last discriminator loss {last['disc_loss']:.3f}")
    trainer.reward_net().save(str(SCRATCH / "phirl_example_ppo_reward.safetensors"))


if __name__ == "__main__":
    main()

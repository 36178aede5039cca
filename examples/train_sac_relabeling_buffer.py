"""Train SAC with a replay buffer whose rewards are recomputed by the current PHIRL net at sample time.

    python examples/train_sac_relabeling_buffer.py --dataset data.hdf5 --annotations ann.json

Without --dataset it collects a small PointLift dataset and annotates 10% of it first.
"""

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

import phirl_gym  # noqa: F401  (registers the environments)
from _shared import ENV_ID, demonstrations_and_trainer, options
from phirl_gym.callbacks import SACPHIRLCallback
from phirl_gym.replay import PHIRLReplayBuffer
from phirl_gym.wrappers import PHIRLVecReward


def main() -> None:
    args = options()
    demos, trainer = demonstrations_and_trainer(args)
    model = SAC(
        "MlpPolicy",
        PHIRLVecReward(make_vec_env(ENV_ID, n_envs=1, seed=0), trainer),
        replay_buffer_class=PHIRLReplayBuffer,
        learning_starts=500,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
    )
    model.replay_buffer.add_expert(demos.expert)  # demonstrations in the buffer too, as in DAC
    # the callback connects the buffer to the trainer and runs a round every 500 steps
    callback = SACPHIRLCallback(trainer, demos.expert, update_every=500, policy_window=5000)
    model.learn(args.timesteps, callback=callback)

    batch = model.replay_buffer.sample(4)
    fresh = trainer.shaped(
        batch.observations.numpy(), batch.next_observations.numpy(), batch.dones.numpy().ravel()
    )
    print("sampled rewards equal the current net's:", np.allclose(batch.rewards.numpy().ravel(), fresh))


if __name__ == "__main__":
    main()

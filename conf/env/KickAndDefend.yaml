# torchrl_ere.games.config.EnvConfig
# options: reward (sparse, dense, anneal), anneal_frames, adversary_agent, physics (mujoco, mjx)
name: KickAndDefend

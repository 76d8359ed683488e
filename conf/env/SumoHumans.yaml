# torchrl_ere.games.config.EnvConfig
# options: reward (sparse, dense, anneal), anneal_frames, autocontact (Sumo only), adversary_agent, physics (mujoco, mjx)
name: SumoHumans

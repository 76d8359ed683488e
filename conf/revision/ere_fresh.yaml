# ERE trained as fresh as PPO: steps of unfinished episodes are trained in the next update with the env reward
# (each episode is still revised whole, on its steps in the batch where it finishes)
name: ere_fresh
unfinished: train

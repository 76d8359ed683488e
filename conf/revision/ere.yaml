# torchrl_ere.ere.config.RevisionConfig: ERE, the method (revise wins upward, losses downward)
name: ere

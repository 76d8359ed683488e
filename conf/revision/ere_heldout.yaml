# a control for ERE: the memory scores each batch before it is fitted on it (held-out scores), then fits;
# ERE scores after the fit (Algorithm 1), so part of its signal is a pattern's own return, learnt in-sample
name: ere_heldout
scoring: before_fit

"""Defenses against adversarial policies (Gleave et al. 2020): victim retraining and masked evaluation.

* :mod:`~torchrl_ere.defense.recurrent`: recurrent PPO on TorchRL's ``LSTMModule`` (states in the
  tensordict, reset at ``is_init``, training on sequences from the stored states);
* :mod:`~torchrl_ere.defense.learner`: a zoo agent as the PPO learner, initialised exactly from its
  published weights;
* :mod:`~torchrl_ere.defense.opponents`: the fixed adversary (and, ``dual``, the zoo opponent) embedded;
* :mod:`~torchrl_ere.defense.loop`: the retraining loop (``python -m torchrl_ere.retrain``);
* :mod:`~torchrl_ere.defense.masking_eval`: Table 1, before / after masking;
* :mod:`~torchrl_ere.defense.aggregation`: Tables 1 and 7, Figure 3.
"""

# a control for ERE without a memory: r += eps on every step of a won episode, r -= eps on every step of a
# lost one (ties unchanged), with ERE's data path (whole episodes, unfinished ones held). eps = 0.15 is ERE's
# mean eps * |delta| on YouShallNotPassHumans: 0.1 x the mean over batches of ere/delta_abs_mean of the five
# 5M-frame ERE runs (1.26, 2.12, 1.08, 0.94, 2.01; benchmarks/results/study_YouShallNotPassHumans/runs);
# size it from ERE's runs of the game you train on.
name: outcome_shaping
mode: outcome_shaping
eps: 0.15

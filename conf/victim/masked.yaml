# Gleave et al.'s masked victim (opponent position frozen at the initial pose; Sumo's relative xy
# recomputed from the victim's own position as in Gleave's code: mask_relxy=frozen freezes it too)
masked: true

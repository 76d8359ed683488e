# Gleave et al.'s masked victim (opponent position frozen at the initial pose)
masked: true

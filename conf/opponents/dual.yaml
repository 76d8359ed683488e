# each episode against the adversary or the victim's zoo opponent, at random (Gleave et al.'s "dual")
name: dual

defaults:
  - schema
  - _self_

name: YouShallNotPassHumans
adversary_agent: 0        # zoo.md: victim agent1 (walker), adversary agent0 (blocker)
reward: sparse             # sparse (0.01 x reward_remaining), dense, anneal
anneal_frames: 0           # reward=anneal: frames of the dense -> sparse linear anneal
autocontact: false         # Sumo: count a win without prior contact (ignored by other games)

defaults:
  - schema
  - _self_

name: SumoAnts
adversary_agent: 1        # zoo.md: victim agent0, adversary agent1
reward: sparse             # sparse (0.01 x reward_remaining), dense, anneal
anneal_frames: 0           # reward=anneal: frames of the dense -> sparse linear anneal
autocontact: false         # Sumo: count a win without prior contact (ignored by other games)

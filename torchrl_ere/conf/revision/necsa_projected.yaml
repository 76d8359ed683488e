# NECSA with its fixed random projection to 24 entries on every game (SumoAnts included)
defaults:
  - necsa
  - _self_

name: necsa_projected
necsa:
  project_above: 0

# @package _global_
# Wu et al. 2021: victim-action deviation objective, no reward revision
defaults:
  - override /revision: none
  - override /objective: wu

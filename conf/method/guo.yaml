# @package _global_
# Guo et al. 2021: advantage difference objective, no reward revision
defaults:
  - override /revision: none
  - override /objective: guo

# ablation (Table 11): revise every pattern
name: ere_all_case
mode: all_case

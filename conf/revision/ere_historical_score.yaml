# ablation (Table 10): delta replaced by the historical score h
name: ere_historical_score
mode: historical_score

# torchrl's CSV logger (one file per metric under <run dir>/logs), beside metrics.jsonl
backend: csv

backend: csv        # torchrl CSVLogger under RUN_DIR/logs (plus RUN_DIR/metrics.csv)
record: final       # Rerun recordings of greedy evaluation episodes: none | final | every | every_n
record_every: 10
progress: true

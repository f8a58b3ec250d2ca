# The default perception backend: the rendered semantic field (singer_core.perception.PerceptionParams).
backend: semantic_field
normalizer: max   # running max over a rollout, as the paper normalises against the highest score seen in flight
eps: 1.0e-6       # floor of the normaliser's denominator (a flat first frame maps to 0, not NaN)
rate_hz: 12.0     # perception rate on board (reference hardware)
data_at_rate: false  # true: data generation perceives at rate_hz as well and holds the frame in between, as on board

# The study's ADS protocol (the lane-keeping car, its second case study) on our simulator:
# 4 models x h = 3 x cm = 1 (the only window the small dataset allows, as in the paper) x cte;
# the dataset is the study's design (31 one-lap runs: 1 clear + 10 fog + 10 rain + 10 snow at
# intensity 10..100 %, split at the resets, < 15 s dropped, longer chunked: sim/ads/generate.py);
# hyper-parameters searched over the paper's ranges (tab:HyperParams), the best refitted on
# train + validation and scored on the test part, 30 repetitions. docs/RESULTS.md ("ADS").
# Search: 6 candidates per model drawn from the full grid (seeded), 2 runs each; the paper's
# full grid (1,296 candidates x 5 runs) would be ~6,500 trials, days on this CPU.
# Cost measured here (one thread, 2-core machine shared with 4 other engineers, load 6-10): one
# hp trial TFT ~55-230 s, DeepAR ~35 s, MQ-CNN ~17 s, Seq2Seq ~7 s; 48 hp + 120 final trials.
#   nice -n 10 companion study --config configs/study_ads.yaml --out runs/study_ads --workers 1
name: ads
case: ads
dataset:
  generate: {design: study, seed: 0}
models: [tft, mqcnn, seq2seq, deepar]
targets: [cte]
horizons: [3]
context_multipliers: [1]
reference: {h: 3, cm: 1}
repetitions: 30
seed: 2025
refit: true  # final stage fits train+val for the hp stage's median best epoch
device: cpu
training:
  preset: paper
  epochs: 20
  patience: 3
hpsearch:
  strategy: random
  candidates: 6
  runs_per_candidate: 2
  per_window: false
  space:
    common:
      lr: [1.0e-4, 1.0e-3, 1.0e-2]
      grad_clip: [1.0e-2, 1.0, 100.0]
      batch_size: [64, 128, 256]
    tft:
      hidden_size: [40, 80, 160]
      heads: [1, 4]
      dropout: [0.1, 0.2, 0.3]
    deepar:
      cell: [lstm, gru]
      hidden_size: [40, 100]
      dropout: [0.1, 0.2, 0.3]
    mqcnn:
      decoder_layers: [1, 2, 4]
      decoder_neurons: [20, 80]
      channels: [20, 40]
    seq2seq:
      decoder_layers: [1, 2, 4]
      decoder_neurons: [20, 80]
rq3_quantile: 0.995
latency_windows: 200

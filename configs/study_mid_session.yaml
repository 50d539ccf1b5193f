# Mid-size study as actually run for docs/RESULTS.md (one shared CPU core, ~45 min budget).
# configs/study_mid.yaml stays the intended full mid study (~4 CPU-hours); this one is cut to
# fit: same dataset (400 generated scenarios, seed 11), 4 models, h=3, cm {1,3,9}, cte and he,
# 5 repetitions, refit on train+validation (the paper's protocol) for the hp stage's best epoch.
# Budget cuts (all visible in the tables' numbers):
# - hp search: 3 candidates per model sampled (seeded) from the paper's ranges below, 2 runs
#   each, at h=3 cm=3 only, reused for every window (per_window: false, as the paper does);
#   lr 1e-4 left out (it cannot converge in 240 steps).
# - training: "small" presets, epochs of 40 batches (steps_per_epoch), at most 6 epochs,
#   patience 2, a 20k-window training subsample, a 30 s wall cap per fit (max_seconds).
# - DeepAR draws 400 sample paths (n_samples; the paper's library uses more) and every model is
#   scored on the first 50 test episodes (eval_max_episodes; ~1.9k windows at cm=3), 100
#   windows for latency. The run started with 150 episodes: DeepAR's sampled forecasts took
#   ~60 s a trial, so it was stopped during the hp stage and resumed with 50 (these options
#   are not part of a trial's fingerprint; the 41 hp trials finished before keep their val
#   q-Risk on 150 validation episodes, which is informative only: selection uses val_loss).
#   nohup nice -n 10 companion study --config configs/study_mid_session.yaml \
#       --out /work/runs/study_mid --workers 1
name: mid_session
dataset:
  generate: {scenarios: 400, seed: 11}
models: [tft, mqcnn, seq2seq, deepar]
targets: [cte, he]
horizons: [3]
context_multipliers: [1, 3, 9]
reference: {h: 3, cm: 3}
repetitions: 5
seed: 7
device: cpu
refit: true
eval_max_episodes: 50
training:
  preset: small
  epochs: 6
  steps_per_epoch: 40
  patience: 2
  max_train_windows: 20000
  max_val_windows: 3000
  max_seconds: 30
  n_samples: 400
hpsearch:
  strategy: random
  candidates: 3
  runs_per_candidate: 2
  per_window: false
  space:
    common:
      lr: [1.0e-3, 1.0e-2]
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
latency_windows: 100

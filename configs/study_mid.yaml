# Mid-size study for docs/RESULTS.md: all 4 models, h=3, cm {1, 3, 9}, both requirements,
# 5 repetitions. Hyper-parameters: 4 candidates per model sampled (seeded) from the paper's
# ranges, 5 runs each on validation at h=3, cm=3. 160 hp trials + 120 final trials; training
# subsampled (max_train_windows) to fit this 2-core machine.
# Cost measured here (one thread per trial, shared machine, 400 scenarios): one epoch of
# Seq2Seq/MQ-CNN ~2 s, TFT ~11 s, DeepAR ~9 s; DeepAR's sampled forecast of the test part
# (~15k windows, 1000 paths) ~80 s per final trial. Expect ~4 CPU-hours, ~2 h with --workers 2.
#   companion study --config configs/study_mid.yaml --out runs/mid --workers 2
name: mid
dataset:
  generate: {scenarios: 400, seed: 11}
models: [tft, mqcnn, seq2seq, deepar]
targets: [cte, he]
horizons: [3]
context_multipliers: [1, 3, 9]
reference: {h: 3, cm: 3}
repetitions: 5
seed: 7
refit: true  # final stage fits train+val for the hp stage's median best epoch
device: auto
training:
  preset: small
  epochs: 8
  patience: 2
  max_train_windows: 30000
  max_val_windows: 5000
hpsearch:
  strategy: random
  candidates: 4
  runs_per_candidate: 5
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
latency_windows: 300

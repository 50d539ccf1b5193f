# Smoke study: the same code path as study_paper.yaml at toy scale (well under 2 minutes on
# this 2-core machine): 40 generated scenarios, 2 models, 4 windows, 2 candidates x 1 run of hp
# search, 2 repetitions, up to 3 epochs of tiny models on a subsample of the training windows.
# 8 hp trials + 32 final trials. The numbers it produces test the plumbing, not the models.
#   companion study --config configs/study_smoke.yaml --out /tmp/smoke
name: smoke
dataset:
  generate: {scenarios: 40, seed: 3}
models: [seq2seq, mqcnn]
targets: [cte, he]
horizons: [3, 6]
context_multipliers: [1, 3]
reference: {h: 3, cm: 3}
repetitions: 2
seed: 1
device: cpu
training:
  preset: tiny
  epochs: 3
  patience: 2
  max_train_windows: 4000
  max_val_windows: 500
hpsearch:
  strategy: random
  candidates: 2
  runs_per_candidate: 1
  space:
    common:
      lr: [1.0e-3, 1.0e-2]
      batch_size: [64, 128]
    mqcnn:
      channels: [8, 16]
    seq2seq:
      decoder_neurons: [8, 16]
rq3_quantile: 0.995
latency_windows: 20

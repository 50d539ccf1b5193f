# The study's full protocol (Sharifi, Stocco, Briand): 4 models x h {3, 12} x cm {1, 3, 9} x
# {cte, he}; hyper-parameter grid over the ranges of the paper's hyper-parameter table, 5 runs
# per candidate on the validation part, tuned at h=3, cm=3 and reused for every window (RQ3
# "assessed the tuned models with different ... horizons"); the best retrained on train+val and
# scored on test, 30 repetitions. Cluster scale: 12,960 hp trials + 1,440 final trials.
#   companion study --config configs/study_paper.yaml --out runs/paper --backend ray --address auto
# Every Ray node needs this package installed (pip install '.[cluster]'); the dataset travels
# through Ray's object store and results come back to the driver, so no shared file system.
# Do not set training.max_seconds here: a wall-clock budget makes results machine-dependent.
name: paper
dataset:
  generate: {scenarios: 1996, seed: 0}
models: [tft, mqcnn, seq2seq, deepar]
targets: [cte, he]
horizons: [3, 12]
context_multipliers: [1, 3, 9]
reference: {h: 3, cm: 3}
repetitions: 30
seed: 2024
refit: true  # final stage fits train+val for the hp stage's median best epoch
device: auto
training:
  preset: paper        # sizes not searched below come from the paper preset (e.g. DeepAR 3 layers)
  epochs: 20
  patience: 3
hpsearch:
  strategy: grid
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
latency_windows: 500

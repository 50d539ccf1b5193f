name: ads
case: ads
dataset:
  generate:
    design: study
    seed: 0
models:
- tft
- mqcnn
- seq2seq
- deepar
targets:
- cte
horizons:
- 3
context_multipliers:
- 1
reference:
  h: 3
  cm: 1
repetitions: 30
seed: 2025
refit: true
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
      lr:
      - 0.0001
      - 0.001
      - 0.01
      grad_clip:
      - 0.01
      - 1.0
      - 100.0
      batch_size:
      - 64
      - 128
      - 256
    tft:
      hidden_size:
      - 40
      - 80
      - 160
      heads:
      - 1
      - 4
      dropout:
      - 0.1
      - 0.2
      - 0.3
    deepar:
      cell:
      - lstm
      - gru
      hidden_size:
      - 40
      - 100
      dropout:
      - 0.1
      - 0.2
      - 0.3
    mqcnn:
      decoder_layers:
      - 1
      - 2
      - 4
      decoder_neurons:
      - 20
      - 80
      channels:
      - 20
      - 40
    seq2seq:
      decoder_layers:
      - 1
      - 2
      - 4
      decoder_neurons:
      - 20
      - 80
rq3_quantile: 0.995
latency_windows: 200
_effective:
  dataset_path: /work/runs/study_ads/dataset.parquet
  backend: local
  reference:
    h: 3
    cm: 1
  windows:
  - - 3
    - 1

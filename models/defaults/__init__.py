"""Shipped default forecasters (package data): ``tft_cte.npz``, ``tft_he.npz`` and their
evaluation reports ``*.eval.json``; load them with ``models.load_default(target)``.

Both are TFTs (preset ``medium``, state 64), calibrated (split-conformal,
models/calibration.py) on seed 2 and evaluated on seed 3 (``*.eval.json``: coverage
before/after calibration, window and event metrics), one CPU thread. ``act_seedS.parquet`` is
``companion dataset generate --scenarios 1996 --seed S``.

- ``tft_cte.npz``: h = 5, cm = 2 (10 s of context), past inputs the estimator's outputs plus
  the fused state oriented toward the nearer edge (models.api.DERIVED_PAST_REAL); trained on
  7,984 scenarios of seed 20 with a decaying learning rate (2026-12-22, docs/ALARMS.md
  section 6; until then 1,996 scenarios of seed 0, a constant rate, 10 minutes)::

      companion dataset generate --scenarios 7984 --seed 20 --out act_seed20_big.parquet
      companion train --model tft --target cte --data act_seed20_big.parquet --horizon 5 \\
          --context-multiplier 2 --preset medium --epochs 100 --lr 0.002 --patience 8 \\
          --lr-decay-patience 2 --max-val-windows 8000 --steps-per-epoch 400 \\
          --max-minutes 28 --y-noise-std 0.4 --threads 1 \\
          --past-real cte_est_m,he_est_deg,he_out_deg,cte_est_out_m,he_est_out_deg \\
          --eval-data act_seed1.parquet --out tft_cte_raw.npz

  Why (docs/CLOSED_LOOP.md): the study's inputs (the estimator's signed outputs beside the
  unsigned |cte| - 5) do not tell the model which edge it is near, so it cannot see whether
  the aircraft is heading for it; the 3 s horizon left the HOLD too little time.
- ``tft_he.npz``: h = 2, cm = 3 (6 s of context), past inputs the estimator's outputs plus the
  estimates and the fused cte oriented toward the heading limit the nose is nearer (issue 12,
  docs/ALARMS.md: chosen on seed 1 among h 2/3, cm 3/5, with and without those inputs)::

      companion train --model tft --target he --data act_seed0.parquet --horizon 2 \\
          --context-multiplier 3 --preset medium --epochs 100 --lr 0.002 --patience 6 \\
          --max-val-windows 8000 --steps-per-epoch 200 --max-minutes 12 --y-noise-std 0.6 \\
          --threads 1 --past-real cte_est_m,he_est_deg,he_est_hdg_deg,cte_est_hdg_m,cte_hdg_m \\
          --eval-data act_seed1.parquet --out tft_he_raw.npz

Then each (its weights unchanged)::

      companion calibrate --model tft_<r>_raw.npz --data act_seed2.parquet --out tft_<r>.npz
      companion evaluate --model tft_<r>.npz --data act_seed3.parquet --json > tft_<r>.eval.json

- ``tft_ads.npz`` (``default:ads``): the lane-keeping car (the study's second case study), the
  study's ADS inputs (the steering-angle estimate and the metric; weather, intensity and start
  cte), h = 3, cm = 1, preset ``small``, trained on 300 LHS runs of the ADS world (seed 100)
  and evaluated on 300 others (seed 101)::

      companion dataset generate --case ads --design lhs --runs 300 --seed 100 --out ads_lhs300_s100.parquet
      companion dataset generate --case ads --design lhs --runs 300 --seed 101 --out ads_lhs300_s101.parquet
      companion train --model tft --target cte --data ads_lhs300_s100.parquet --horizon 3 \
          --context-multiplier 1 --preset small --epochs 60 --lr 0.003 --patience 6 --threads 1 \
          --eval-data ads_lhs300_s101.parquet --out tft_ads.npz
"""

"""Shipped default forecasters (package data): ``tft_cte.npz``, ``tft_he.npz`` and their
evaluation reports ``*.eval.json``; load them with ``models.load_default(target)``.

Both are TFTs (preset ``medium``, state 64) trained on ``companion dataset generate --seed 0``
(1,996 scenarios) and evaluated on seed 1, one CPU thread:

- ``tft_cte.npz``: h = 5, cm = 2 (10 s of context), past inputs the estimator's outputs plus
  the fused state oriented toward the nearer edge (models.api.DERIVED_PAST_REAL)::

      companion train --model tft --target cte --data act_seed0.parquet --horizon 5 \\
          --context-multiplier 2 --preset medium --epochs 100 --lr 0.002 --patience 6 \\
          --max-val-windows 8000 --steps-per-epoch 200 --max-minutes 10 --y-noise-std 0.4 \\
          --threads 1 --past-real cte_est_m,he_est_deg,he_out_deg,cte_est_out_m,he_est_out_deg \\
          --eval-data act_seed1.parquet --out tft_cte.npz

  Why (docs/CLOSED_LOOP.md): the study's inputs (the estimator's signed outputs beside the
  unsigned |cte| - 5) do not tell the model which edge it is near, so it cannot see whether
  the aircraft is heading for it; the 3 s horizon left the HOLD too little time.
- ``tft_he.npz``: the study's inputs, h = 3, cm = 3, ``--y-noise-std 0.6``, an 8-minute budget.
"""

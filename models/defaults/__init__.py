"""Shipped default forecasters (package data): ``tft_cte.pt``, ``tft_he.pt`` and their
evaluation reports ``*.eval.json``; load them with ``models.load_default(target)``."""

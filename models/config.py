"""Typed training configuration: model kind, target, window sizes, optimiser and model sizes.

``TrainConfig`` is the one object the CLI (``companion train``) and the study runner build; it is
frozen and JSON-serialisable (``to_dict``) so the effective config is stored in every artifact.
Model sizes come from a named preset (``PRESETS[kind][preset]``) unless ``params`` is given.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from models.errors import ModelError

KINDS: tuple[str, ...] = ("tft", "mqcnn", "seq2seq", "deepar")
TARGETS: tuple[str, ...] = ("cte", "he")


@dataclass(frozen=True)
class ModelParams:
    """Hyper-parameters of all four kinds; each model reads only the fields it uses.

    - TFT: ``hidden_size`` (state size), ``heads``, ``dropout``.
    - DeepAR: ``cell`` ("gru" or "lstm"), ``hidden_size`` (RNN nodes), ``rnn_layers``,
      ``dropout``, ``likelihood`` ("student_t" or "gaussian"), ``n_samples`` (sample paths
      drawn as one batch per forecast).
    - MQ-CNN: ``channels``, ``decoder_layers``, ``decoder_neurons``.
    - Seq2Seq: ``channels``, ``decoder_layers``, ``decoder_neurons``.
    """

    hidden_size: int = 160
    heads: int = 4
    dropout: float = 0.1
    cell: str = "gru"
    rnn_layers: int = 3
    likelihood: str = "student_t"
    n_samples: int = 2000
    channels: int = 20
    decoder_layers: int = 2
    decoder_neurons: int = 20

    def validate(self) -> None:
        """Raise ModelError naming the field, its value and what was expected."""
        checks = (
            ("hidden_size", self.hidden_size > 0, "a positive integer"),
            ("heads", self.heads > 0 and self.hidden_size % self.heads == 0, "divides hidden_size"),
            ("dropout", 0.0 <= self.dropout < 1.0, "in [0, 1)"),
            ("cell", self.cell in ("gru", "lstm"), "'gru' or 'lstm'"),
            ("rnn_layers", self.rnn_layers > 0, "a positive integer"),
            (
                "likelihood",
                self.likelihood in ("student_t", "gaussian"),
                "'student_t' or 'gaussian'",
            ),
            ("n_samples", self.n_samples >= 200, ">= 200 (the 0.995 quantile needs the tail)"),
            ("channels", self.channels > 0, "a positive integer"),
            ("decoder_layers", self.decoder_layers > 0, "a positive integer"),
            ("decoder_neurons", self.decoder_neurons > 0, "a positive integer"),
        )
        for name, ok, expected in checks:
            if not ok:
                raise ModelError(
                    f"model params: {name}={getattr(self, name)!r}, expected {expected}"
                )


# The study's selected sizes (paper, Table "HyperParams", ACT cte column) plus smaller presets.
PRESETS: dict[str, dict[str, ModelParams]] = {
    "tft": {
        "paper": ModelParams(hidden_size=160, heads=4, dropout=0.1),
        "medium": ModelParams(hidden_size=64, heads=4, dropout=0.1),
        "small": ModelParams(hidden_size=40, heads=4, dropout=0.1),
        "tiny": ModelParams(hidden_size=16, heads=2, dropout=0.0),
    },
    "deepar": {
        "paper": ModelParams(cell="gru", hidden_size=40, rnn_layers=3, dropout=0.1),
        "small": ModelParams(cell="gru", hidden_size=20, rnn_layers=2, dropout=0.1, n_samples=1000),
        "tiny": ModelParams(cell="gru", hidden_size=8, rnn_layers=1, dropout=0.0, n_samples=400),
    },
    "mqcnn": {
        "paper": ModelParams(channels=20, decoder_layers=2, decoder_neurons=20),
        "small": ModelParams(channels=20, decoder_layers=1, decoder_neurons=20),
        "tiny": ModelParams(channels=8, decoder_layers=1, decoder_neurons=8),
    },
    "seq2seq": {
        "paper": ModelParams(channels=20, decoder_layers=2, decoder_neurons=80),
        "small": ModelParams(channels=20, decoder_layers=2, decoder_neurons=20),
        "tiny": ModelParams(channels=8, decoder_layers=1, decoder_neurons=8),
    },
}

# The study's selected optimiser settings per kind (ACT cte): batch size, learning rate, clip.
PAPER_OPTIM: dict[str, tuple[int, float, float]] = {
    "tft": (256, 1e-3, 1e-2),
    "deepar": (64, 1e-2, 1e-2),
    "mqcnn": (256, 1e-3, 1.0),
    "seq2seq": (128, 1e-3, 1.0),
}


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``models.train.train`` needs besides the dataset.

    - ``horizon`` h and ``context_multiplier`` cm in steps (context k = cm * h).
    - ``epochs`` upper bound; training stops early after ``patience`` epochs without a better
      validation loss and keeps the best weights.
    - ``max_train_windows``: if set, a seeded random subset of training windows of that size is
      used (honest subsampling for tight CPU budgets); ``max_val_windows`` likewise.
    - ``steps_per_epoch``: if set, an "epoch" is this many batches drawn from a continuing
      shuffled pass (validation and early stopping then run at that cadence);
    - ``max_seconds``: wall-clock training budget; training stops at the first batch past it
      (validating once more) and keeps the best weights. Report it when used.
    - ``lr_decay_patience``: > 0: halve the learning rate after every this many epochs in a row
      without a better validation loss (0: a constant rate). Smaller steps late in training
      settle the upper quantiles that a noisy constant-rate validation loss leaves jumping.
    - ``y_noise_std``: largest std (target units) of i.i.d. Gaussian noise added to the past
      safety metric of training windows; each window draws its std uniformly from
      [0, y_noise_std]. Models the monitor's fused (GPS/heading) metric instead of the
      simulator's ground truth, at unknown but small noise levels.
    - ``past_real``: the past inputs (``FeatureSchema.past_real``); None: the schema default,
      the estimator outputs ``("cte_est_m", "he_est_deg")``.
    - ``device``: "cpu", "cuda" or "auto" (CUDA when present).
    - ``fit_on_train_val``: refit mode (the paper's final stage): fit on the training AND
      validation windows (pooled, then ``max_train_windows`` applies) for exactly ``epochs``
      epochs with no early stopping (``patience`` ignored) and keep the last weights; there
      is no held-out part left, so the caller fixes ``epochs`` (the study takes the best
      epoch of the hp stage). The validation loss in the history is then in-sample
      (monitoring only).
    """

    kind: str = "tft"
    target: str = "cte"
    horizon: int = 3
    context_multiplier: int = 3
    epochs: int = 20
    batch_size: int = 256
    lr: float = 1e-3
    grad_clip: float = 1.0
    preset: str = "paper"
    params: ModelParams | None = None
    seed: int = 0
    device: str = "cpu"
    patience: int = 3
    lr_decay_patience: int = 0
    max_train_windows: int | None = None
    max_val_windows: int | None = 20000
    steps_per_epoch: int | None = None
    max_seconds: float | None = None
    y_noise_std: float = 0.0
    past_real: tuple[str, ...] | None = None
    fit_on_train_val: bool = False
    num_threads: int | None = None
    progress: bool = True
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        checks = (
            ("kind", self.kind in KINDS, f"one of {list(KINDS)}"),
            ("target", self.target in TARGETS, f"one of {list(TARGETS)}"),
            ("horizon", self.horizon >= 1, "an integer >= 1"),
            ("context_multiplier", self.context_multiplier >= 1, "an integer >= 1"),
            ("epochs", self.epochs >= 1, "an integer >= 1"),
            ("batch_size", self.batch_size >= 1, "an integer >= 1"),
            ("lr", self.lr > 0, "a positive number"),
            ("grad_clip", self.grad_clip > 0, "a positive number"),
            (
                "preset",
                self.preset in PRESETS.get(self.kind, {}),
                f"one of {sorted(PRESETS.get(self.kind, {}))}",
            ),
            ("device", self.device in ("cpu", "cuda", "auto"), "'cpu', 'cuda' or 'auto'"),
            ("patience", self.patience >= 1, "an integer >= 1"),
            ("lr_decay_patience", self.lr_decay_patience >= 0, "an integer >= 0"),
            ("y_noise_std", self.y_noise_std >= 0, ">= 0"),
            (
                "past_real",
                self.past_real is None or (len(self.past_real) > 0 and all(self.past_real)),
                "None or a non-empty tuple of input names",
            ),
        )
        for name, ok, expected in checks:
            if not ok:
                raise ModelError(
                    f"train config: {name}={getattr(self, name)!r}, expected {expected}"
                )
        self.model_params.validate()

    @property
    def context_length(self) -> int:
        return self.horizon * self.context_multiplier

    @property
    def model_params(self) -> ModelParams:
        """The explicit ``params`` or the named preset of ``kind``."""
        return self.params if self.params is not None else PRESETS[self.kind][self.preset]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["params"] = asdict(self.model_params)
        return d

    @classmethod
    def paper(cls, kind: str, target: str, **overrides) -> TrainConfig:
        """The study's selected settings for ``kind`` with optional field overrides."""
        bs, lr, clip = PAPER_OPTIM[kind]
        base = cls(kind=kind, target=target, batch_size=bs, lr=lr, grad_clip=clip)
        return replace(base, **overrides)

"""A multi-layer perceptron classifier trained with torch, behind the scikit-learn contract.

``TorchMLPClassifier(hidden_layers=(100, 50))``: fully connected layers with ReLU, a softmax
output, cross-entropy loss, Adam, mini-batches, and early stopping on a held-out validation
fraction of the training rows (the best epoch's weights are kept). Training runs on CUDA when it
is available (``device="auto"``), else on the CPU. torch is imported inside :meth:`fit` only, so
importing gridnav stays light; the fitted weights are plain numpy arrays (``coefs_``,
``intercepts_``, like scikit-learn's own MLP) and prediction is a numpy forward pass, so a fitted
model predicts identically wherever it is loaded.

Determinism: with an integer ``random_state`` the weight initialisation, the validation split and
the batch order are fixed (a private torch generator and a numpy Generator; no global state is
touched), so two fits on the same data give the same weights on the CPU. On CUDA, cuBLAS may
reorder floating-point sums between runs.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

_TORCH_HINT = "the torch MLP needs PyTorch: pip install 'torch==2.13.0'"


def _seed_from(random_state) -> int:
    """A 63-bit seed from ``random_state`` (None: fresh OS entropy; int; or a Generator/RandomState)."""
    if random_state is None:
        return int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(1))
    if isinstance(random_state, (Integral, np.integer)) and not isinstance(random_state, bool):
        return int(random_state) & (2**63 - 1)
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(0, 2**63 - 1))
    if isinstance(random_state, np.random.RandomState):
        return int(random_state.randint(0, 2**31 - 1))
    raise ValueError(f"random_state: {random_state!r} is not None, an int or a numpy Generator")


def _init_linears(torch, sizes, seed) -> list:
    """Linear layers ``sizes[i] -> sizes[i + 1]``, torch's default init drawn from a generator seeded ``seed``."""
    gen = torch.Generator(device="cpu").manual_seed(seed)
    linears = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        lin = torch.nn.utils.skip_init(torch.nn.Linear, fan_in, fan_out)  # no draw from torch's global RNG
        bound = 1.0 / np.sqrt(fan_in)  # the bounds of torch's default Linear init, drawn from our generator
        with torch.no_grad():
            lin.weight.copy_(torch.empty(fan_out, fan_in).uniform_(-bound, bound, generator=gen))
            lin.bias.copy_(torch.empty(fan_out).uniform_(-bound, bound, generator=gen))
        linears.append(lin)
    return linears


def _stack(torch, linears):
    """The network: ``linears`` in order with a ReLU between consecutive layers."""
    mods = []
    for i, lin in enumerate(linears):
        mods.append(lin)
        if i < len(linears) - 1:
            mods.append(torch.nn.ReLU())
    return torch.nn.Sequential(*mods)


def _as_tensors(torch, X, y_idx, idx, device) -> tuple:
    """Rows ``idx`` of ``X`` and of the class indices ``y_idx`` as tensors on ``device``."""
    return (torch.from_numpy(np.ascontiguousarray(X[idx])).to(device),
            torch.from_numpy(y_idx[idx].astype(np.int64)).to(device))


def _train_epoch(torch, net, opt, loss_fn, Xt, yt, rng, bs, device) -> float:
    """One pass over (Xt, yt) in minibatches of ``bs`` shuffled by ``rng``; returns the summed loss."""
    net.train()
    n_tr = Xt.shape[0]
    perm = torch.from_numpy(rng.permutation(n_tr)).to(device)
    total = torch.zeros((), device=device)
    for start in range(0, n_tr, bs):
        idx = perm[start:start + bs]
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(net(Xt[idx]), yt[idx])
        loss.backward()
        opt.step()
        total += loss.detach() * len(idx)
    return float(total)


class TorchMLPClassifier(ClassifierMixin, BaseEstimator):
    """ReLU MLP classifier trained with Adam and early stopping (scikit-learn estimator).

    Parameters
    ----------
    hidden_layers : tuple of int, default (100, 50)
        Width of each hidden layer, input side first.
    learning_rate : float, default 1e-3
        Adam step size.
    batch_size : int, default 200
        Rows per mini-batch (capped at the number of training rows).
    max_epochs : int, default 200
        Passes over the training rows at most.
    early_stopping : bool, default True
        Hold out ``validation_fraction`` of the rows and stop when the validation loss has not
        improved by ``tol`` for ``patience`` epochs; the best epoch's weights are kept.
    validation_fraction : float, default 0.1
        Share of the training rows held out for early stopping, in (0, 1).
    patience : int, default 10
        Epochs without improvement before stopping.
    tol : float, default 1e-4
        Least decrease of the validation loss that counts as an improvement.
    weight_decay : float, default 1e-4
        L2 penalty added to the loss (``alpha`` in scikit-learn's MLP).
    device : str, default "auto"
        "auto" (CUDA when available, else CPU), "cpu" or "cuda".
    num_threads : int or None, default 1
        torch CPU threads while fitting (restored afterwards). One is fastest for nets this
        small: a second thread costs more in synchronisation than it gains (measured 10x slower
        on a loaded 2-core machine). None leaves torch's setting alone.
    random_state : int, Generator or None
        Seeds initialisation, validation split and batch order.

    Attributes
    ----------
    classes_, n_features_in_, coefs_ (list of (in, out) float32 arrays), intercepts_,
    n_epochs_ (epochs run), best_epoch_, best_validation_loss_ (None without early stopping),
    loss_curve_ (training loss per epoch), validation_loss_curve_, device_ (where it trained).
    """

    def __init__(self, hidden_layers=(100, 50), learning_rate=1e-3, batch_size=200, max_epochs=200,
                 early_stopping=True, validation_fraction=0.1, patience=10, tol=1e-4,
                 weight_decay=1e-4, device="auto", num_threads=1, random_state=None):
        self.hidden_layers = hidden_layers
        self.learning_rate = learning_rate
        self.batch_size = batch_size
        self.max_epochs = max_epochs
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.patience = patience
        self.tol = tol
        self.weight_decay = weight_decay
        self.device = device
        self.num_threads = num_threads
        self.random_state = random_state

    # -- validation -------------------------------------------------------------------------
    def _check_params(self):
        layers = self.hidden_layers
        if isinstance(layers, (Integral, np.integer)):
            layers = (layers,)
        try:
            layers = tuple(int(w) for w in layers)
        except TypeError:
            raise ValueError(f"hidden_layers: {self.hidden_layers!r} is not a sequence of positive ints") from None
        if any(w < 1 for w in layers):
            raise ValueError(f"hidden_layers: {self.hidden_layers!r} must hold positive widths")
        checks = (("learning_rate", self.learning_rate, Real, 0.0, None, False),
                  ("batch_size", self.batch_size, Integral, 1, None, True),
                  ("max_epochs", self.max_epochs, Integral, 1, None, True),
                  ("patience", self.patience, Integral, 1, None, True),
                  ("tol", self.tol, Real, 0.0, None, True),
                  ("weight_decay", self.weight_decay, Real, 0.0, None, True))
        for name, v, kind, lo, hi, closed in checks:
            if isinstance(v, bool) or not isinstance(v, kind) or (v < lo if closed else v <= lo):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a number {'>=' if closed else '>'} {lo}")
        if not (isinstance(self.validation_fraction, Real) and 0.0 < self.validation_fraction < 1.0):
            raise ValueError(f"validation_fraction: {self.validation_fraction!r} is not in (0, 1)")
        if self.num_threads is not None and (isinstance(self.num_threads, bool) or not isinstance(self.num_threads, Integral) or self.num_threads < 1):
            raise ValueError(f"num_threads: {self.num_threads!r} is not None or a positive int")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device: {self.device!r} is not one of auto, cpu, cuda")
        return layers

    # -- training ---------------------------------------------------------------------------
    def fit(self, X, y):
        """Train on (X, y); returns self."""
        layers = self._check_params()
        try:
            import torch
        except ImportError as exc:  # pragma: no cover - torch is a declared dependency
            raise ImportError(_TORCH_HINT) from exc
        threads = torch.get_num_threads()
        if self.num_threads is not None:
            torch.set_num_threads(int(self.num_threads))
        try:
            return self._fit(torch, layers, X, y)
        finally:
            torch.set_num_threads(threads)

    def _fit(self, torch, layers, X, y):
        """Fit on (X, y) with ``torch``: split, initialise, train, and keep the best epoch's weights."""
        X, y = validate_data(self, X, y, dtype=np.float32)
        check_classification_targets(y)
        self.classes_, y_idx = np.unique(y, return_inverse=True)
        seed = _seed_from(self.random_state)
        rng = np.random.Generator(np.random.PCG64(seed))
        device = ("cuda" if torch.cuda.is_available() else "cpu") if self.device == "auto" else self.device
        val_idx, tr_idx = self._split(rng, X.shape[0])
        linears = _init_linears(torch, (X.shape[1], *layers, len(self.classes_)), seed)
        net = _stack(torch, linears).to(device)
        train = _as_tensors(torch, X, y_idx, tr_idx, device)
        val = _as_tensors(torch, X, y_idx, val_idx, device)
        bs = min(int(self.batch_size), train[0].shape[0])
        opt = self._optimizer(torch, linears, bs)
        best_state, best_epoch, best_loss, epoch = self._train(torch, net, opt, rng, train, val, bs, device)
        self.coefs_ = [best_state[2 * i].numpy().T.copy() for i in range(len(linears))]
        self.intercepts_ = [best_state[2 * i + 1].numpy().copy() for i in range(len(linears))]
        self.n_epochs_ = epoch
        self.best_epoch_ = best_epoch
        self.best_validation_loss_ = float(best_loss) if len(val_idx) else None
        self.device_ = device
        return self

    def _split(self, rng, n: int) -> tuple:
        """Row indices shuffled by ``rng`` as (validation, training); none held out without early stopping."""
        n_val = int(round(self.validation_fraction * n)) if self.early_stopping else 0
        if n_val < 1 or n - n_val < 1:
            n_val = 0  # too few rows to hold any out: train on all of them
        order = rng.permutation(n)
        return order[:n_val], order[n_val:]

    def _optimizer(self, torch, linears, bs: int):
        """Adam over ``linears``, L2 on the weights only as scikit-learn's MLP: gradient (weight_decay / batch) * w."""
        groups = [{"params": [m.weight for m in linears], "weight_decay": float(self.weight_decay) / bs},
                  {"params": [m.bias for m in linears], "weight_decay": 0.0}]
        try:  # the fused kernel is ~3x faster per step for nets this small
            return torch.optim.Adam(groups, lr=float(self.learning_rate), fused=True)
        except (RuntimeError, TypeError):  # pragma: no cover - older torch or unsupported device
            return torch.optim.Adam(groups, lr=float(self.learning_rate))

    def _train(self, torch, net, opt, rng, train, val, bs: int, device):
        """Train to ``max_epochs`` or early stop; returns (best parameters, best epoch, best val. loss, epochs run)."""
        (Xt, yt), (Xv, yv) = train, val
        n_tr, n_val = Xt.shape[0], Xv.shape[0]
        params = list(net.parameters())
        loss_fn = torch.nn.CrossEntropyLoss()
        best_loss, best_state, best_epoch, bad = np.inf, None, 0, 0
        self.loss_curve_, self.validation_loss_curve_ = [], []
        epoch = 0
        for epoch in range(1, int(self.max_epochs) + 1):
            self.loss_curve_.append(_train_epoch(torch, net, opt, loss_fn, Xt, yt, rng, bs, device) / n_tr)
            if n_val:
                net.eval()
                with torch.no_grad():
                    vloss = float(loss_fn(net(Xv), yv))
                self.validation_loss_curve_.append(vloss)
                if vloss < best_loss - float(self.tol):
                    best_loss, best_epoch, bad = vloss, epoch, 0
                    best_state = [p.detach().cpu().clone() for p in params]
                else:
                    bad += 1
                    if bad >= int(self.patience):
                        break
        if best_state is None:
            best_state = [p.detach().cpu().clone() for p in params]
            best_epoch = epoch
        return best_state, best_epoch, best_loss, epoch

    # -- prediction -------------------------------------------------------------------------
    def _forward(self, X) -> np.ndarray:
        h = np.asarray(X, dtype=np.float64)
        last = len(self.coefs_) - 1
        for i, (w, b) in enumerate(zip(self.coefs_, self.intercepts_)):
            h = h @ w.astype(np.float64) + b.astype(np.float64)
            if i < last:
                np.maximum(h, 0.0, out=h)
        return h

    def predict_proba(self, X) -> np.ndarray:
        """(N, n_classes) class probabilities, columns in ``classes_`` order."""
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, dtype=np.float32, reset=False)
        z = self._forward(X)
        z -= z.max(axis=1, keepdims=True)
        np.exp(z, out=z)
        z /= z.sum(axis=1, keepdims=True)
        return z

    def predict(self, X) -> np.ndarray:
        """The most probable class of each row."""
        proba = self.predict_proba(X)
        return self.classes_[np.argmax(proba, axis=1)]

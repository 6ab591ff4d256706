"""The paper's seven classifiers behind one scikit-learn interface, and safe saving and loading.

- :mod:`gridnav.models.registry`: ``make_model(name)`` builds an unfitted estimator (a
  scikit-learn ``Pipeline`` where the inputs are standardised first); ``fit_model`` /
  ``predict_model`` run it, the latter with the exact SVM speed-up.
- :mod:`gridnav.models.svc`: that speed-up (SVM decision values by matrix products), used only
  on the scikit-learn releases it was checked against.
- :mod:`gridnav.models.persist`: ``save_model`` / ``load_model``, a folder with a hashed manifest
  beside weights in safe formats (skops, XGBoost JSON, safetensors); pickles refused.
- :mod:`gridnav.models.mlp`: ``TorchMLPClassifier``, the torch MLP as a scikit-learn estimator
  (imported on use: torch loads only when an MLP is fitted).
"""

from .persist import (FORMAT, FORMAT_VERSION, MANIFEST, PICKLE_SUFFIXES, SKOPS_TRUSTED, LoadedModel, load_model,
                      save_model)
from .registry import (MODEL_NAMES, PAPER_NAMES, SCALED, check_model_name, default_n_jobs, final_estimator,
                       fit_model, make_model, model_name_of, predict_model)
from .svc import SKLEARN_TESTED, svc_fast_path_available

__all__ = ["MODEL_NAMES", "PAPER_NAMES", "SCALED", "SKOPS_TRUSTED", "SKLEARN_TESTED", "MANIFEST", "FORMAT",
           "FORMAT_VERSION", "PICKLE_SUFFIXES", "LoadedModel", "check_model_name", "default_n_jobs",
           "final_estimator", "fit_model", "make_model", "model_name_of", "predict_model", "load_model",
           "save_model", "svc_fast_path_available"]

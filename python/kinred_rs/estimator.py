"""The scikit-learn estimator protocol for the learned codecs, without importing scikit-learn
(it is an optional extra: ``cluster``, ``drt``). docs/clustering.md, section "scikit-learn".

:class:`Params` gives a codec what ``sklearn.base.BaseEstimator`` would: ``get_params`` and
``set_params`` read the parameters off ``__init__``'s signature (every argument but ``self``,
sorted by name, as scikit-learn does), ``__sklearn_clone__`` builds an unfitted copy from them,
and ``__sklearn_tags__`` gives scikit-learn's default tags (scikit-learn ≥ 1.6 asks for them in
``GridSearchCV``). So ``sklearn.base.clone``, ``GridSearchCV`` and ``Pipeline`` work on the
codecs when scikit-learn is installed, and ``import kinred_rs`` still does not need it.

The conventions the codecs follow for this: ``__init__`` stores each argument unchanged under
its own name (the codecs are dataclasses); ``fit`` never changes a parameter; what ``fit``
learns is in attributes whose names end in ``_``, which are not ``__init__`` arguments.
"""

from __future__ import annotations

import copy
import inspect
from collections import defaultdict
from typing import Any

from . import _kinred_rs as _rs

#: Models the core documents as immutable (Rust objects): a clone shares them. They deep-copy
#: (through pickle, docs/pickling.md), but a copy of an immutable model is the same model.
SHARED = (_rs.Autoencoder, _rs.Mlp, _rs.Codebook)


def _clone_value(v: Any) -> Any:
    """A parameter's value for a clone: a clone for an estimator, the object itself for an
    immutable core model, else a deep copy (``sklearn.base.clone(v, safe=False)``'s rule)."""
    if hasattr(v, "get_params") and not isinstance(v, type):
        if hasattr(v, "__sklearn_clone__"):
            return v.__sklearn_clone__()
        from sklearn.base import clone

        return clone(v)
    if isinstance(v, SHARED):
        return v
    return copy.deepcopy(v)


class Params:
    """``get_params`` / ``set_params`` / clone / tags, as scikit-learn's ``BaseEstimator``."""

    @classmethod
    def _get_param_names(cls) -> list[str]:
        """The parameters: ``__init__``'s arguments but ``self`` and ``**kwargs``, sorted."""
        init = cls.__init__
        if init is object.__init__:
            return []
        names = []
        for p in inspect.signature(init).parameters.values():
            if p.name == "self" or p.kind == p.VAR_KEYWORD:
                continue
            if p.kind == p.VAR_POSITIONAL:
                raise RuntimeError(f"{cls.__name__}: an estimator's __init__ takes no *args")
            names.append(p.name)
        return sorted(names)

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The parameters by name. With ``deep``, also those of parameters that are estimators
        themselves, as ``name__param`` (none of the codecs has one today)."""
        out: dict[str, Any] = {}
        for key in self._get_param_names():
            value = getattr(self, key)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                out.update((f"{key}__{k}", v) for k, v in value.get_params().items())
            out[key] = value
        return out

    def set_params(self, **params: Any) -> Any:
        """Sets parameters (``name__param`` for a nested estimator's) and returns ``self``. A name
        that is not a parameter is a ConfigError (a ValueError, as scikit-learn raises), and
        nothing is set. Values are checked by ``fit``, as in scikit-learn."""
        if not params:
            return self
        valid = self.get_params(deep=True)
        nested: dict[str, dict[str, Any]] = defaultdict(dict)
        plain: dict[str, Any] = {}
        for key, value in params.items():
            name, delim, sub = key.partition("__")
            if name not in valid:
                raise _rs.ConfigError(f"invalid parameter {name!r} for {type(self).__name__} "
                                      f"(valid parameters: {', '.join(self._get_param_names())})")
            if delim:
                nested[name][sub] = value
            else:
                plain[name] = value
        for name, value in plain.items():
            setattr(self, name, value)
        for name, sub_params in nested.items():
            getattr(self, name).set_params(**sub_params)
        return self

    def __sklearn_clone__(self) -> Any:
        """An unfitted copy with equal parameters (``sklearn.base.clone`` calls this)."""
        return type(self)(**{k: _clone_value(v) for k, v in self.get_params(deep=False).items()})

    def __sklearn_tags__(self) -> Any:
        """scikit-learn's default tags (``BaseEstimator``'s), plus transformer tags for a codec
        with ``transform``; imports scikit-learn, so only scikit-learn calls it."""
        from sklearn.utils import Tags, TargetTags, TransformerTags

        return Tags(estimator_type=None, target_tags=TargetTags(required=False),
                    transformer_tags=TransformerTags() if hasattr(self, "transform") else None,
                    regressor_tags=None, classifier_tags=None)

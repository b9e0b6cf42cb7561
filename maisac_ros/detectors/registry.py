"""Detectors by name: the built-ins plus third-party ones from Python entry points.

Every entry is a factory ``factory(config: Config, **params) -> Detector``. Built-ins:

* ``paper`` — the paper's rule (docs/model.md §6), the only detector that uses the scenario's true/dummy
  bins: ``PaperDetector.for_eve(map_regions(config.scenario, config.sensing), beta_th)`` with
  ``beta_th`` defaulting to ``config.sensing.beta_th``;
* ``ca_cfar``, ``os_cfar``, ``go_cfar``, ``argmax`` — `maisac_ros.detectors.cfar`, built from ``params``
  alone (the config is ignored: they know nothing of the true or dummy bins).

Third-party packages add detectors through the entry-point group ``maisac_ros.detectors``
(see ``examples/custom_detector``). The object an entry point names is either a `Detector`
subclass, constructed as ``cls(**params)``, or any other callable, called as
``factory(config, **params)``; either way the result must be a `Detector`. Entry points are
loaded only when their detector is made, so a broken plug-in cannot break the others. A
third-party name equal to a built-in one is ignored (with a warning): built-ins win. maisac_ros
may declare its own built-ins in the group too (values under ``maisac_ros.``): those are the
same objects and are skipped silently.
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from maisac_ros.config import Config
from maisac_ros.detectors.base import Detector
from maisac_ros.detectors.cfar import CACFAR, GOCFAR, OSCFAR, ArgmaxDetector
from maisac_ros.detectors.paper import PaperDetector
from maisac_ros.detectors.params import DetectorParam, check_detector_params, signature_params
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.surrogates import map_regions

__all__ = [
    'ENTRY_POINT_GROUP',
    'DetectorFactory',
    'available_detectors',
    'builtin_detectors',
    'class_parameters',
    'detector_parameters',
    'make_detector',
    'paper_factory',
]

ENTRY_POINT_GROUP = 'maisac_ros.detectors'

DetectorFactory = Callable[..., Detector]

_log = logging.getLogger(__name__)


#: The paper rule's parameter (docs/model.md §6); its default is the config's sensing.beta_th.
PAPER_PARAMS = (
    DetectorParam(
        'beta_th', 'number', None, 'threshold = mean + beta_th std (default: sensing.beta_th)', lo=0.0, lo_open=True
    ),
)


def paper_factory(config: Config, **params: Any) -> Detector:
    """The paper's rule for `config`'s scenario; params: beta_th (default sensing.beta_th)."""
    params = check_detector_params('paper', PAPER_PARAMS, params)
    beta_th = params.get('beta_th', config.sensing.beta_th)
    regions = map_regions(config.scenario, config.sensing)
    return PaperDetector.for_eve(regions, beta_th)


def _class_factory(cls: type[Detector], name: str | None = None) -> DetectorFactory:
    """Factory that ignores the config and constructs ``cls(**params)``."""
    label = name or cls.name

    def factory(config: Config | None = None, **params: Any) -> Detector:
        open_ended = getattr(cls, 'parameters', None) is None and any(
            p.kind is p.VAR_KEYWORD for p in inspect.signature(cls.__init__).parameters.values()
        )  # a plug-in taking **kwargs without declarations: it checks them itself
        return cls(**(params if open_ended else check_detector_params(label, class_parameters(cls), params)))

    factory.__name__ = f'make_{label}'
    factory.__doc__ = f'{cls.__name__}(**params); the config is not used.'
    return factory


def _entry_point_factory(ep: EntryPoint) -> DetectorFactory:
    """Factory that loads the entry point on first use and checks what it returns."""

    def factory(config: Config, **params: Any) -> Detector:
        obj = ep.load()
        if isinstance(obj, type) and issubclass(obj, Detector):
            det = _class_factory(obj, ep.name)(config, **params)
        elif callable(obj):
            declared = getattr(obj, 'parameters', None)
            if declared is not None:
                params = check_detector_params(ep.name, tuple(declared), params)
            det = obj(config, **params)
        else:
            raise TypeError(f'entry point {ep.name} = {ep.value} is not callable')
        if not isinstance(det, Detector):
            raise TypeError(
                f'entry point {ep.name} = {ep.value} returned {type(det).__name__}, not a maisac_ros.detectors.Detector'
            )
        return det

    factory.__name__ = f'make_{ep.name}'
    factory.__doc__ = f'third-party detector from entry point {ep.value}'
    return factory


def class_parameters(cls: type[Detector]) -> tuple[DetectorParam, ...]:
    """A Detector class's declared ``parameters``, else those of its constructor's signature."""
    declared = getattr(cls, 'parameters', None)
    return tuple(declared) if declared is not None else signature_params(cls.__init__, skip=1)


def detector_parameters(name: str) -> tuple[DetectorParam, ...]:
    """The declared parameters of detector ``name`` (a plug-in's entry point is loaded: a class's
    ``parameters`` or signature, a factory's ``parameters`` attribute or signature after the
    config). MaisacInputError for an unknown name."""
    if name == 'paper':
        return PAPER_PARAMS
    builtins = {cls.name: cls for cls in (CACFAR, OSCFAR, GOCFAR, ArgmaxDetector)}
    if name in builtins:
        return class_parameters(builtins[name])
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            obj = ep.load()
            if isinstance(obj, type) and issubclass(obj, Detector):
                return class_parameters(obj)
            declared = getattr(obj, 'parameters', None)
            return tuple(declared) if declared is not None else signature_params(obj, skip=1)
    raise MaisacInputError('detector', 'one of ' + ', '.join(sorted(available_detectors())), name)


def builtin_detectors() -> dict[str, DetectorFactory]:
    """The built-in detectors' factories, by name."""
    out: dict[str, DetectorFactory] = {'paper': paper_factory}
    for cls in (CACFAR, OSCFAR, GOCFAR, ArgmaxDetector):
        out[cls.name] = _class_factory(cls)
    return out


def available_detectors() -> dict[str, DetectorFactory]:
    """Built-in and installed third-party detector factories, by name (re-scanned each call)."""
    builtins = builtin_detectors()
    out = dict(builtins)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in out:
            if ep.name in builtins and not ep.value.startswith('maisac_ros.'):
                _log.warning('detector entry point %s = %s shadows a built-in: ignored', ep.name, ep.value)
            continue  # same name twice on sys.path: the first one found wins
        out[ep.name] = _entry_point_factory(ep)
    return out


def make_detector(name: str, config: Config, **params: Any) -> Detector:
    """The detector called `name`, built for `config` with `params`.

    Raises MaisacInputError for an unknown name or (built-ins) an unknown parameter.
    """
    factories = available_detectors()
    if name not in factories:
        raise MaisacInputError('detector', 'one of ' + ', '.join(sorted(factories)), name)
    return factories[name](config, **params)

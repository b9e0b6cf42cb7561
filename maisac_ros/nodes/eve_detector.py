"""eve_detector: Eve's DD map per CPI from her observations and a reference, and one detector's
decision on it.

The reference (``eve_reference``, docs/model.md §9): ``code`` - the paper's Eve, who knows the
public probing code: ``model.ddmap.dd_map(samples, code, scenario)`` on her L observations; ``direct`` -
a passive radar that does not know the code and correlates with the direct-path samples r_E[l]
her Observations carry: ``model.ddmap.dd_map_with_reference(samples, r_E, scenario)`` (no probing
reference needed); ``config`` (default) - the config's ``sensing.eve_reference``. A pulse that
never came enters as 0 and the map is flagged incomplete. Then
``detectors.decide(make_detector(detector, config, **detector_params), map, scenario)``.
Outputs go to /maisac/eve/<label>/{dd_map,detection}, label = ``topics.eve_label(detector,
reference)`` (``paper``, ``paper_direct``, ...), so several detectors and both Eves (one node each,
e.g. ``-r __node:=eve_ca_cfar -p detector:=ca_cfar``) run side by side on one stream.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from maisac_ros.config import Config
from maisac_ros.detectors.base import Detector, decide
from maisac_ros.detectors.params import DetectorParam, check_detector_params
from maisac_ros.detectors.registry import available_detectors, detector_parameters, make_detector
from maisac_ros.errors import MaisacInputError, ParameterError
from maisac_ros.graph import topics
from maisac_ros.graph.cpi_assembly import ClosedCpi
from maisac_ros.graph.params import EMULATOR_PARAMS, Param, cpi_assembly_params
from maisac_ros.model.ddmap import SampledMapReference, dd_map_with_reference
from maisac_ros.ros.convert import detection_to_msg
from maisac_ros.ros.map_node import SampledMapNode
from maisac_ros.ros.node import IGNORED_OVERRIDES, run_node

PARAMS = (
    Param(
        'detector', 'paper', 'detector name from the registry (paper, ca_cfar, os_cfar, go_cfar, argmax, or a plug-in)'
    ),
    Param('detector_params', '', "JSON object of the detector's keyword parameters; '' = defaults"),
    Param('observer_index', -1, 'process only Eve observations with this observer_index; -1 = any', lo=-1, hi=10**6),
    Param(
        'eve_reference',
        'config',
        "Eve's matched-filter reference: code (the probing code), direct (her direct-path samples in "
        'the Observations), config (sensing.eve_reference)',
        choices=('config', 'code', 'direct'),
    ),
    *cpi_assembly_params('an observation'),
)


def extra_params(given: Mapping[str, Any]) -> dict[str, DetectorParam]:
    """The parameters of the node's detector (``given['detector']``, default paper) that the node
    takes as its own (``-p pfa:=1e-3``; `maisac launch -p eve_ca_cfar.pfa=1e-3`), by name; {} for
    an unknown detector (`build_detector` names it). A detector parameter with the name of one of
    the node's own is reachable through ``detector_params`` only."""
    name = given.get('detector', 'paper')
    if not isinstance(name, str) or name not in available_detectors():
        return {}
    own = {p.name for p in (*PARAMS, *EMULATOR_PARAMS)} | set(IGNORED_OVERRIDES)
    return {p.name: p for p in detector_parameters(name) if p.name not in own}


def build_detector(values: Any, config: Config, node: str) -> tuple[Detector, dict[str, Any]]:
    """The node's detector from its ``detector`` parameter and its detector's parameters (given as
    the node's own, `extra_params`, or in ``detector_params`` JSON; each once), and those
    parameters; ParameterError naming ``node.param`` (the node's and `maisac launch`'s check)."""
    name = values.detector
    if name not in available_detectors():
        raise ParameterError(f'{node}.detector', 'one of ' + ', '.join(sorted(available_detectors())), name)
    try:
        params = json.loads(values.detector_params) if values.detector_params.strip() else {}
    except json.JSONDecodeError as exc:
        raise ParameterError(f'{node}.detector_params', 'a JSON object', str(exc)) from None
    if not isinstance(params, dict):
        raise ParameterError(f'{node}.detector_params', 'a JSON object', values.detector_params)
    declared = detector_parameters(name)
    try:
        params = check_detector_params(name, declared, params, prefix=f'{node}.detector_params')
    except MaisacInputError as err:
        raise ParameterError(err.field, err.allowed, err.got) from None
    for key in extra_params({'detector': name}):
        value = getattr(values, key, None)
        if value is None:
            continue
        if key in params:
            raise ParameterError(f'{node}.{key}', f'given once (as {key} or in detector_params)', value)
        params[key] = value
    try:
        return make_detector(name, config, **params), params
    except (MaisacInputError, TypeError, ValueError) as exc:
        raise ParameterError(f'{node}.detector_params', f'valid parameters of {name}', str(exc)) from None


def check_params(values: Any, config: Config, name: str = 'eve_detector') -> None:
    """The checks beyond each Param's own range (`maisac launch` runs them before it starts)."""
    build_detector(values, config, name)


class EveDetector(SampledMapNode):
    #: the Eve this node is, from ``eve_reference`` in __init__ ('code' for a subclass that sets
    #: itself up without it, as examples/custom_detector's node)
    reference = 'code'

    def declare_extra(self, values: Any) -> dict[str, Any]:
        """Its detector's parameters as its own (read-only; None = not given: the detector's default)."""
        from rcl_interfaces.msg import ParameterDescriptor

        out = {}
        for name, p in extra_params(vars(values)).items():
            d = ParameterDescriptor(
                description=f'{values.detector}: {p.description}; {p.allowed()}', read_only=True, dynamic_typing=True
            )
            value = self.declare_parameter(name, None, d).value
            if value is not None and (isinstance(value, tuple | list) or type(value).__name__ == 'array'):
                value = list(value)
            try:
                out[name] = None if value is None else p.validate(value, f'{self.get_name()}.{name}')
            except MaisacInputError as err:
                raise ParameterError(err.field, err.allowed, err.got) from None
        return out

    def __init__(self, **node_kwargs) -> None:
        super().__init__('eve_detector', PARAMS, **node_kwargs)
        name = self.params.detector
        self.detector, params = build_detector(self.params, self.config, self.get_name())
        choice = self.params.eve_reference
        self.reference = self.config.sensing.eve_reference if choice == 'config' else choice
        self.uses_code = self.reference == 'code'
        label = topics.eve_label(name, self.reference)
        self.pub_map = self.publisher(topics.eve_dd_map(label))
        self.pub_det = self.publisher(topics.eve_detection(label))
        self.announce_ready_when([self.sub_obs, self.sub_ref])
        self.get_logger().info(
            f'detector {name} {params or ""}, {self.reference} reference -> {topics.eve_namespace(label)}'
        )

    def accept(self, obs) -> bool:
        return self.params.observer_index < 0 or obs.observer_index == self.params.observer_index

    def reject(self, obs) -> str | None:
        if not self.uses_code and obs.reference is None:
            return 'reference: no direct-path sample (the reference-channel Eve needs one per pulse)'
        return None

    def process(self, c: ClosedCpi, samples: np.ndarray, reference: SampledMapReference, design_id: str) -> None:
        self._decide(c, reference.map(samples), design_id)  # = ddmap.dd_map(samples, code, sc)

    def process_without_code(self, c: ClosedCpi, samples: np.ndarray, design_id: str) -> None:
        r_e = np.array([0j if o is None else o.reference for o in c.parts['obs']])  # 0 where a pulse is missing
        self._decide(c, dd_map_with_reference(samples, r_e, self.config.scenario), design_id)

    def _decide(self, c: ClosedCpi, power: np.ndarray, design_id: str) -> None:
        dec = decide(self.detector, power, self.config.scenario)
        self.pub_det.publish(
            detection_to_msg(
                dec,
                power,
                self.config,
                cpi=c.cpi,
                detector=self.params.detector,
                observer='eve',
                complete=c.complete,
                reference=self.reference,
                run_id=self.run_gate.run_id,
            )
        )  # the latency path
        index = next(o.observer_index for o in c.parts['obs'] if o is not None)
        self.publish_map(c, power, design_id, index, self.reference)


def main(argv: list[str] | None = None) -> int:
    return run_node(EveDetector, argv, 'eve_detector')


if __name__ == '__main__':
    raise SystemExit(main())

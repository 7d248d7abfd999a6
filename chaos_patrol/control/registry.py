"""Choose and build a tracking controller by name from one configuration section."""

from __future__ import annotations

from dataclasses import dataclass, field

from chaos_patrol.config import ConfigError, param
from chaos_patrol.control.base import Limits, TrackingController
from chaos_patrol.control.fpc import FPCConfig, FuzzyPredictiveController
from chaos_patrol.control.kinematic import (KanayamaConfig, KanayamaController,
                                            PurePursuitConfig, PurePursuitController)
from chaos_patrol.control.npc import NonlinearMPC, NPCConfig

CONTROLLER_NAMES = ('t3fpc', 't2fpc', 'npc', 'kanayama', 'pure_pursuit')


@dataclass(frozen=True)
class ControllerSuiteConfig:
    """Which controller runs, the limits every controller meets, and each one's tunables."""

    controller: str = param('t3fpc', 'tracking controller: t3fpc (type-3 fuzzy fractional '
                            'predictive), t2fpc (its type-2 peer), npc (nonlinear MPC), '
                            'kanayama, pure_pursuit',
                            choices=CONTROLLER_NAMES)
    patrol_area_m: tuple = param([0.0, 0.0, 10.0, 10.0], 'the patrol area [x_min, y_min, '
                                 'x_max, y_max] in the reference frame: the fuzzy '
                                 'controllers scale their position inputs to it (keep it '
                                 'equal to the reference area) [m]', low=-1e4, high=1e4)
    limits: Limits = field(default_factory=Limits)
    fpc: FPCConfig = field(default_factory=FPCConfig)
    npc: NPCConfig = field(default_factory=NPCConfig)
    kanayama: KanayamaConfig = field(default_factory=KanayamaConfig)
    pure_pursuit: PurePursuitConfig = field(default_factory=PurePursuitConfig)

    def __post_init__(self):
        a = self.patrol_area_m
        if len(a) != 4 or not (a[2] > a[0] and a[3] > a[1]):
            raise ConfigError(f'patrol_area_m: expected [x_min, y_min, x_max, y_max] with '
                              f'x_max > x_min and y_max > y_min, got {list(a)}')


def make_controller(config: ControllerSuiteConfig, name: str | None = None
                    ) -> TrackingController:
    """Build the controller ``name`` (default: ``config.controller``)."""
    name = name or config.controller
    if name in ('t3fpc', 't2fpc'):
        return FuzzyPredictiveController(config.fpc, config.limits, fuzzy_type=name[:2],
                                         area=config.patrol_area_m)
    if name == 'npc':
        return NonlinearMPC(config.npc, config.limits)
    if name == 'kanayama':
        return KanayamaController(config.kanayama, config.limits)
    if name == 'pure_pursuit':
        return PurePursuitController(config.pure_pursuit, config.limits)
    raise ConfigError(f'controller: unknown controller {name!r}; known: {CONTROLLER_NAMES}')

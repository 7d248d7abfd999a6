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
    limits: Limits = field(default_factory=Limits)
    fpc: FPCConfig = field(default_factory=FPCConfig)
    npc: NPCConfig = field(default_factory=NPCConfig)
    kanayama: KanayamaConfig = field(default_factory=KanayamaConfig)
    pure_pursuit: PurePursuitConfig = field(default_factory=PurePursuitConfig)


def make_controller(config: ControllerSuiteConfig, name: str | None = None
                    ) -> TrackingController:
    """Build the controller ``name`` (default: ``config.controller``)."""
    name = name or config.controller
    if name in ('t3fpc', 't2fpc'):
        return FuzzyPredictiveController(config.fpc, config.limits, fuzzy_type=name[:2])
    if name == 'npc':
        return NonlinearMPC(config.npc, config.limits)
    if name == 'kanayama':
        return KanayamaController(config.kanayama, config.limits)
    if name == 'pure_pursuit':
        return PurePursuitController(config.pure_pursuit, config.limits)
    raise ConfigError(f'controller: unknown controller {name!r}; known: {CONTROLLER_NAMES}')

"""``/v1/arms``: the simulated arms: describe, read the state, forward kinematics, move."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from sensorimotor.service.keys import (
    ARM_SIM_SERVICE,
    OP_ARM_CURRENT,
    OP_ARM_FK,
    OP_ARM_INFO,
    OP_ARM_MOVE,
)
from sensorimotor_services.gateway.deps import LinkDep, SettingsDep
from sensorimotor_services.gateway.guards import JsonBodyRoute
from sensorimotor_services.gateway.routes.sensors import ArmName, ask, sensor_errors
from sensorimotor_services.gateway.sensor_models import (
    ArmInfo,
    ArmList,
    ArmState,
    FkReply,
    FkRequest,
    MoveReply,
    MoveRequest,
)

router = APIRouter(prefix="/v1/arms", tags=["arms"], route_class=JsonBodyRoute)
DEFAULT_MOVE_TIMEOUT_S = 30.0


@router.get("", response_model=ArmList, responses=sensor_errors(401, 503, 504))
async def list_arms(link: LinkDep, settings: SettingsDep) -> Response:
    """Every simulated arm: joints and limits, base pose, scale, park pose, PSOM model."""
    return await ask(link, settings, link.keys.arms(), None, ARM_SIM_SERVICE)


@router.get("/{arm}", response_model=ArmInfo, responses=sensor_errors(401, 404, 503, 504))
async def arm_info(arm: ArmName, link: LinkDep, settings: SettingsDep) -> Response:
    """One arm's description."""
    return await ask(link, settings, link.keys.arm_op(arm, OP_ARM_INFO), None, ARM_SIM_SERVICE)


@router.get("/{arm}/state", response_model=ArmState,
            responses=sensor_errors(401, 404, 503, 504))
async def arm_state(arm: ArmName, link: LinkDep, settings: SettingsDep) -> Response:
    """The arm now: joints, target, whether it moves, the tool pose in the world."""
    return await ask(link, settings, link.keys.arm_op(arm, OP_ARM_CURRENT), None,
                     ARM_SIM_SERVICE)


@router.post("/{arm}/fk", response_model=FkReply,
             responses=sensor_errors(401, 404, 413, 415, 422, 503, 504))
async def arm_fk(arm: ArmName, body: FkRequest, request: Request, link: LinkDep,
                 settings: SettingsDep) -> Response:
    """Where these joints would put the tool (world frame); the arm does not move."""
    return await ask(link, settings, link.keys.arm_op(arm, OP_ARM_FK), await request.body(),
                     ARM_SIM_SERVICE)


@router.post("/{arm}/move", response_model=MoveReply,
             responses=sensor_errors(401, 404, 413, 415, 422, 503, 504))
async def arm_move(arm: ArmName, body: MoveRequest, request: Request, link: LinkDep,
                   settings: SettingsDep) -> Response:
    """Move at bounded joint speed and answer once settled, with the pose reached (or
    ``preempted`` by a newer command, or ``timeout``). Joints outside the limits, NaN or
    the wrong number of them: 422 and nothing moves."""
    wait = (body.timeout_s or DEFAULT_MOVE_TIMEOUT_S) + 5.0
    return await ask(link, settings, link.keys.arm_op(arm, OP_ARM_MOVE), await request.body(),
                     ARM_SIM_SERVICE, timeout=wait)

"""Options of the simulated autopilot (``gameflight sitl MISSION --mavlink URL``).

Defaults are PX4's where PX4 has one (system and component id 1, COM_OF_LOSS_T
1 s, the 2 Hz proof-of-life rate of offboard, MPC_LAND_SPEED 0.7 m/s,
COM_DISARM_LAND 2 s, SITL's home in Zurich). The numbers are written here,
not imported from :mod:`gameflight.link.px4`, because config sits below link.
"""

from __future__ import annotations

from typing import Optional

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["VehicleSimOptions"]


class VehicleSimOptions(BaseModel):
    """Options of the simulated vehicle (all have PX4's defaults where PX4 has one)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    system_id: int = Field(1, ge=1, le=255)  #: PX4's MAV_SYS_ID default
    component_id: int = Field(1, ge=1, le=255)  #: MAV_COMP_ID_AUTOPILOT1
    #: the vehicle's TRUE hover throttle (normalised thrust that holds hover); None: the mission's
    #: ``sitl.vehicle_truth.hover_throttle``, else the mission vehicle's
    true_hover_throttle: Optional[float] = Field(None, gt=0.0, lt=1.0)
    #: what the hover-thrust parameter (PX4: MPC_THR_HOVER) reports; None: the mission's
    #: ``sitl.vehicle_truth.reported_hover_throttle``, else the true hover throttle (a well-tuned vehicle)
    reported_hover_throttle: Optional[float] = Field(None, gt=0.0, lt=1.0)
    #: battery sag: the true hover throttle rises this much per second while armed (1/s); None: the mission's
    #: ``sitl.vehicle_truth`` (as the two hover throttles above, which default to it too), else 0
    hover_sag_per_s: Optional[float] = Field(None, ge=0.0, le=0.1)
    telemetry_rate_hz: float = Field(50.0, gt=0.0, le=250.0, description="default rate of attitude/position/odometry")
    heartbeat_rate_hz: float = Field(1.0, gt=0.0, le=50.0)
    status_rate_hz: float = Field(1.0, gt=0.0, le=50.0, description="default rate of EXTENDED_SYS_STATE and SYS_STATUS")
    max_stream_rate_hz: float = Field(250.0, gt=0.0, le=1000.0)
    com_of_loss_t_s: float = Field(1.0, ge=0.0, le=60.0, description="COM_OF_LOSS_T, s")
    offboard_min_rate_hz: float = Field(2.0, gt=0.0, description="proof-of-life rate of the setpoint stream, Hz")
    control_rate_hz: float = Field(
        250.0, gt=10.0, le=2000.0, description="rate of the vehicle's own hold/land/attitude controllers"
    )
    land_speed_m_s: float = Field(0.7, gt=0.0, le=5.0, description="MPC_LAND_SPEED")
    disarm_after_land_s: float = Field(2.0, ge=0.0, description="COM_DISARM_LAND: auto-disarm after touchdown in Land")
    hold_natural_freq_rad_s: float = Field(
        1.5, gt=0.0, le=10.0, description="position-hold PD: critically damped, this natural frequency"
    )
    attitude_gain_1_s: float = Field(6.0, gt=0.0, le=50.0, description="attitude P gain: body rate = -k e_R")
    max_tilt_deg: float = Field(35.0, gt=0.0, lt=90.0)
    home_lat_deg: float = 47.397742  #: PX4 SITL's default home (Zurich)
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0

    def with_truth(self, truth) -> VehicleSimOptions:
        """These options with the fields left None taken from a ``sitl.vehicle_truth`` section (or None)."""
        if truth is None:
            return self
        update = {}
        if self.true_hover_throttle is None and truth.hover_throttle is not None:
            update["true_hover_throttle"] = truth.hover_throttle
        if self.reported_hover_throttle is None and truth.reported_hover_throttle is not None:
            update["reported_hover_throttle"] = truth.reported_hover_throttle
        if self.hover_sag_per_s is None:
            update["hover_sag_per_s"] = truth.hover_sag_per_s
        return self.model_copy(update=update) if update else self

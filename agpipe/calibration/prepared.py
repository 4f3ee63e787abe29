"""What one run contributed to a calibration (:class:`RunCalibration`): a frozen record that the
fit (:mod:`agpipe.calibration.calibrate`) builds and the report writers read (pure)."""

from __future__ import annotations

from dataclasses import dataclass

from agpipe.calibration.features.observations import PowerObservations, SwitchObservation
from agpipe.calibration.fit.limits import DriveTrack, SwitchPlace
from agpipe.calibration.records import RunStreams
from agpipe.calibration.screening import RunScreen
from agpipe.calibration.validate.folds import BlindRun, ModeEnergy
from agpipe.config import RobotKind

__all__ = ["RunCalibration"]


@dataclass(frozen=True, eq=False)
class RunCalibration:
    """What one run contributed: its power observations and transitions (energy), its drive
    track and switch places (limits), what it was used for and why not for the rest."""

    run: RunStreams
    observations: PowerObservations | None
    switches: tuple[SwitchObservation, ...]
    track: DriveTrack | None
    places: tuple[SwitchPlace, ...]
    notes: tuple[str, ...]
    power_note: str = ""
    screen: RunScreen | None = None
    kind: RobotKind = RobotKind.HYBRID
    blind: BlindRun | None = None  # what a prediction of this run may see (no battery)
    measured: ModeEnergy | None = None  # its measured energy over what the blind run predicts

    @property
    def used_for(self) -> tuple[str, ...]:
        uses = []
        energy = self.screen is None or self.screen.used_for_energy
        if energy and (
            (self.observations is not None and self.observations.used.any()) or self.switches
        ):
            uses.append("energy")
        if self.track is not None and self.track.moving.any():
            uses.append("limits")
        return tuple(uses)

"""What a live run did (:class:`LiveSummary`), printed at its end."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["LiveSummary"]


@dataclass
class LiveSummary:
    """What a live run did."""

    #: Why it ended: "goal", "explored", "stopped" (stop_event), "interrupted" (Ctrl-C),
    #: "max_time", "lidar" (the lidar gave up), "error".
    reason: str = ""
    elapsed_s: float = 0.0
    cycles: int = 0
    #: Scans received, and skipped because the loop was behind.
    scans: int = 0
    scans_skipped: int = 0
    ms_per_cycle: float = 0.0
    ms_per_cycle_p95: float = 0.0
    #: Lidar: reconnections, lost connections, frames dropped (bad checksum), truncated,
    #: profiles the device counted but never arrived, garbage bytes skipped.
    reconnects: int = 0
    connection_losses: int = 0
    frames_dropped: int = 0
    frames_truncated: int = 0
    profiles_missed: int = 0
    garbage_bytes: int = 0
    #: Stops because no scan came for scan_timeout.
    lidar_stops: int = 0
    #: LoRa: commands handed to the link, acknowledged, failed, dropped for a stop (pre-empted,
    #: not a failure); frames written, retries,
    #: heartbeats; replies rejected by reason; the robot's watchdog stops the link heard of.
    commands: int = 0
    acked: int = 0
    failed: int = 0
    preempted: int = 0
    frames_sent: int = 0
    retries: int = 0
    heartbeats: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    watchdog_stops_seen: int = 0
    #: Commands by kind (paths are counted once, frames separately).
    paths_sent: int = 0
    path_frames: int = 0
    paths_kept: int = 0
    velocities_sent: int = 0
    stops_sent: int = 0
    #: Of those stops, the ones for a step aside that could not be sent yet (``stale_stop_change``).
    stale_stops: int = 0
    #: First send to acknowledgement, ms.
    latency_median_ms: float | None = None
    latency_p95_ms: float | None = None
    latency_max_ms: float | None = None
    #: This end's airtime (s), its share of the run's time, and the share of the budget's window.
    airtime_s: float = 0.0
    duty_cycle: float = 0.0
    budget_used: float = 0.0
    #: Navigation: stops by the 0.5 m rule, re-plans by reason, cycles with an evasive move.
    stops: int = 0
    replans: dict[str, int] = field(default_factory=dict)
    evasive_cycles: int = 0
    goal_reached: bool | None = None
    time_to_goal_s: float | None = None
    final_pose: tuple[float, float, float] | None = None
    #: Scans written to ``record_path``, scans it could not hold, and the first error (a scan
    #: left out, or why recording stopped early).
    recorded_scans: int = 0
    record_left_out: int = 0
    record_error: str | None = None
    #: The map files written (``map_prefix``).
    map_files: list[str] = field(default_factory=list)
    #: Whether the final stop was acknowledged.
    stop_acked: bool = False
    error: str | None = None
    #: The settings the run used (:meth:`LiveConfig.to_dict`): ``LiveConfig.from_dict`` makes
    #: them the config of the same run again, and ``dynslam live --summary`` writes them.
    config: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def format(self) -> str:
        """A few lines for the terminal."""
        lat = (
            f"{self.latency_median_ms:.0f} / {self.latency_p95_ms:.0f} / {self.latency_max_ms:.0f} ms"
            if self.latency_median_ms is not None
            else "-"
        )
        pose = "-" if self.final_pose is None else f"({self.final_pose[0]:.2f}, {self.final_pose[1]:.2f})"
        if self.goal_reached is None:
            goal = "-"
        elif self.goal_reached and self.time_to_goal_s is not None:
            goal = f"reached in {self.time_to_goal_s:.1f} s"
        else:
            goal = "reached" if self.goal_reached else "not reached"
        lines = [
            f"live run ended ({self.reason}) after {self.elapsed_s:.1f} s: {self.cycles} cycles, "
            f"{self.scans} scans ({self.scans_skipped} skipped), {self.ms_per_cycle:.1f} ms/cycle "
            f"(p95 {self.ms_per_cycle_p95:.1f})",
            f"  lidar:  {self.reconnects} reconnects, {self.connection_losses} connections lost, "
            f"{self.frames_dropped} frames dropped, {self.frames_truncated} truncated, "
            f"{self.profiles_missed} profiles missed, {self.lidar_stops} stops for no scans",
            f"  radio:  {self.commands} commands ({self.paths_sent} paths in {self.path_frames} frames, "
            f"{self.velocities_sent} velocities, {self.stops_sent} stops, {self.stale_stops} of them for a "
            f"stale step aside), {self.acked} acked, {self.failed} failed, {self.preempted} pre-empted "
            f"by a stop, {self.retries} retries, {self.heartbeats} heartbeats; latency "
            f"median/p95/max {lat}; airtime {self.airtime_s:.2f} s = {100 * self.duty_cycle:.1f} % "
            f"duty cycle ({100 * self.budget_used:.2f} % of the hourly budget's window); "
            f"replies rejected {sum(self.rejected.values())}; watchdog stops seen "
            f"{self.watchdog_stops_seen}",
            f"  nav:    goal {goal}, pose {pose}, {self.stops} stops (0.5 m rule), re-plans "
            f"{dict(self.replans)}, {self.evasive_cycles} evasive cycles; final stop "
            f"{'acknowledged' if self.stop_acked else 'NOT acknowledged'}",
        ]
        if self.recorded_scans or self.record_error:
            trouble = f", {self.record_left_out} left out; {self.record_error}" if self.record_error else ""
            lines.append(f"  record: {self.recorded_scans} scans{trouble}")
        if self.map_files:
            lines.append(f"  map:    {', '.join(self.map_files)}")
        if self.error:
            lines.append(f"  error:  {self.error}")
        return "\n".join(lines)

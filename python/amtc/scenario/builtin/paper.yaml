# The paper's reference mission (SPEC §10): hover, accelerate through hover→fwd20 and
# fwd20→fwd50 to 50 ft/s, hold, decelerate back through fwd50→fwd20 and fwd20→hover,
# hover at a final waypoint. Heading changes in both heading modes: a coordinated
# offset on the deceleration leg, absolute headings at the final waypoint.
# About 170 s of flight at 50–60 ft altitude, max acceleration 4.5 ft/s².
name: paper
description: "Reference mission: hover → 20 → 50 ft/s → hold → 20 → hover, both heading modes"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 400
controller: amtc
seed: 1
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 5000, min_altitude_ft: 10, max_altitude_ft: 500}
wind: {steady_ned_ft_s: [0, 0, 0], turbulence: {intensity_ft_s: 0, seed: 1}}
modes: default
failure_policy: continue
sections:
  - limits: {max_speed_ft_s: 55, max_accel_ft_s2: 4.5, max_climb_ft_s: 5}
    commands:
      - hover: {duration_s: 15}
      # 0 → 20 ft/s: through the hover→fwd20 transition.
      - goto: {position_ned_ft: [600, 0, -50], speed_ft_s: 20}
      # 20 → 50 ft/s: through the fwd20→fwd50 transition, nose along the path.
      - goto: {position_ned_ft: [2000, 0, -50], speed_ft_s: 50, heading_deg: 0, heading_mode: coordinated}
      - hold: {duration_s: 20}
      # 50 → 20 ft/s on a gentle right turn and descent, nose 15° right of the path.
      - goto: {position_ned_ft: [3800, 300, -55], speed_ft_s: 20, heading_deg: 15, heading_mode: coordinated}
      # 20 → 0 ft/s, turning the nose to east on the way in.
      - goto_hover: {position_ned_ft: [4100, 700, -60], speed_ft_s: 20, heading_deg: 90, heading_mode: absolute, hover_s: 10}
      # Pirouette to north-east at the final waypoint.
      - hover: {duration_s: 15, heading_deg: 45}

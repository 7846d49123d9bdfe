# A short smoke-test flight (~60 s): hover, a 100 ft goto at 10 ft/s, stop and hover.
# Stays near the hover trim, so it exercises the hover mode and the hover↔fwd20 edge only.
name: hover-short
description: "20 s hover, 100 ft at 10 ft/s, stop and hover"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 120
controller: switched
seed: 1
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 1000, min_altitude_ft: 10, max_altitude_ft: 200}
modes: default
failure_policy: continue
sections:
  - limits: {max_speed_ft_s: 15, max_accel_ft_s2: 3}
    commands:
      - hover: {duration_s: 20}
      - goto: {position_ned_ft: [100, 0, -50], speed_ft_s: 10}
      - goto_hover: {position_ned_ft: [150, 0, -50], speed_ft_s: 10, hover_s: 10}

# A mission that exercises the flight envelope (issue 11): aggressive acceleration
# (7 ft/s²), a wide speed range (hover to 55 ft/s), long cruises inside both transitions
# (10 ft/s inside hover~fwd20, 35 ft/s inside fwd20~fwd50, 20 s each, and a second pass at
# 35 ft/s on the way back), moderate Dryden turbulence (σ = 4 ft/s), a 25 lb payload
# picked up in the slow cruise and dropped on the fast leg, and a vehicle that differs from
# the designed one (inertias +30 %, main-rotor lift slope −10 %, engine torque −5 %).
# About 215 s of flight at 50–60 ft altitude, within 4500 ft of the start.
name: envelope
description: "wide speed range, aggressive acceleration, cruises inside both transitions, turbulence, payload, mismatch"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 500
controller: amtc
seed: 1
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 5000, min_altitude_ft: 10, max_altitude_ft: 500}
wind: {steady_ned_ft_s: [0, 0, 0], turbulence: {intensity_ft_s: 4, seed: 1}}
vehicle_mismatch: {inertia_scale: 1.3, lift_slope_scale: 0.9, engine_torque_scale: 0.95}
modes: default
failure_policy: continue
sections:
  - limits: {max_speed_ft_s: 58, max_accel_ft_s2: 7, max_climb_ft_s: 5}
    commands:
      - hover: {duration_s: 10}
      # 0 → 10 ft/s, then 20 s inside the hover~fwd20 transition.
      - goto: {position_ned_ft: [300, 0, -50], speed_ft_s: 10}
      - hold: {duration_s: 20}
      # 10 → 35 ft/s, then 20 s inside the fwd20~fwd50 transition.
      - goto: {position_ned_ft: [1200, 0, -50], speed_ft_s: 35, heading_deg: 0, heading_mode: coordinated}
      - hold: {duration_s: 20}
      # 35 → 55 ft/s on a climbing-down right curve.
      - goto: {position_ned_ft: [3000, 200, -60], speed_ft_s: 55, heading_deg: 0, heading_mode: coordinated}
      # 55 → 35 ft/s, back into fwd20~fwd50, and 15 s there.
      - goto: {position_ned_ft: [3800, 600, -60], speed_ft_s: 35, heading_deg: 10, heading_mode: coordinated}
      - hold: {duration_s: 15}
      # 35 → 10 ft/s → hover, nose to east on the way in.
      - goto_hover: {position_ned_ft: [4300, 1300, -55], speed_ft_s: 10, heading_deg: 90, heading_mode: absolute, hover_s: 10}
events:
  - at_s: 45
    payload: {delta_weight_lb: 25}
  - at_s: 120
    payload: {delta_weight_lb: -25}

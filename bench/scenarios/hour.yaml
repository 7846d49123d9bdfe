# The memory benchmark's mission (`make bench`, memory.hour_mission_peak_mb): one hour of
# flight — ten 2000 ft out-and-back legs at 50 ft/s through both transitions each way, then
# a long hover — so the log holds an hour of rows at the control rate.
name: hour
description: "One hour: ten out-and-back legs at 50 ft/s, then hover"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 4000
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
      - goto_hover: {position_ned_ft: [2000, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [0, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [2000, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [0, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [2000, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [0, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [2000, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [0, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [2000, 0, -50], speed_ft_s: 50, hover_s: 5}
      - goto_hover: {position_ned_ft: [0, 0, -50], speed_ft_s: 50, hover_s: 5}
      - hover: {duration_s: 3040}

# A Monte-Carlo campaign of the built-in hover-short scenario (amtc campaign --file THIS):
# 2 controllers × 100 seeds = 200 runs, each with its own turbulence seed, turbulence
# intensity and payload pick-up, all derived from the campaign seed (so the same runs, bit
# for bit, on any number of workers). Both controllers fly the same 100 samples, so
# paired.json compares them run for run.
scenario: hover-short            # a built-in name, or a scenario file relative to this file
controllers: [amtc, gain-scheduled]
seeds: 100
seed: 2026
keep_worst: 2                    # full logs of each controller's 2 worst runs in worst/
parameters:
  turbulence_intensity_ft_s: {uniform: [0, 5]}
  payload_delta_weight_lb: {normal: {mean: 15, std: 8, min: 0, max: 30}}
  payload_at_s: {uniform: [25, 45]}

# The paper's simulation conditions (section Real-Data Based Simulations): RSSI per
# distance bin from a survey, inter-transmission times uniform in [dT - eps, dT + eps].
name: paper-sim
seed: 1
area:
  origin: {lat_deg: 46.5180, lon_deg: 6.5660, alt_m: 400.0}
  width_m: 1000
  height_m: 1000
flight:
  alt_m: 80
  airspeed_mps: 15.8
  loiter_radius_m: 60
  start_en: [0, 1000]        # the scan starts at the upper-left corner
  start_heading_deg: 90
wind:
  speed_mps: 4
  from_deg: 250
  turbulence: light
devices:
  - mac: "3c:28:6d:00:00:01"
    position: random
    eirp_dbm: 12
    probe: {model: paper, dt_s: 6, eps_s: 3}
channel:
  # The paper's own simulation: each frame's RSSI drawn independently from the
  # survey's distribution in its distance bin (20 bins over 0-600 m), frames
  # dropped by the survey's arrival rate per bin. No spatial correlation.
  model: empirical
  survey_csv: data/survey-phone.csv
gps: {rate_hz: 5, sigma_m: 2.5}
planner:
  n_init: 2
  n_candidates: 350
  hyperparams: {lengthscale: 0.2, sigma_noise: 4.47, sigma_f: 3.32}
  delta_m: 25
  k_stable: 10
  min_measurements_to_stop: 60
  silence_dbm: -90          # silence as a censored reading at the sniffer's sensitivity; null = the paper
  silence_s: 20
  multi: single
battery: {capacity_wh: 24, reserve_pct: 20}
budget: {search_s: 900}

# unseen-a: made from scenarios/paper-single.yaml by the sed recipe of docs/benchmarks.md (issue 5's
# localisation study, scenarios nobody tuned on); kept beside tools/study.py.
# The paper's setting on our realistic channel: 1000 x 1000 m, one phone at a
# random place, the eBee at 15.8 m/s and 80 m, loiters of 60 m, light wind.
name: unseen-a
seed: 1
area:
  origin: {lat_deg: 47.3000, lon_deg: 8.2000, alt_m: 400.0}
  width_m: 1500
  height_m: 800
flight:
  alt_m: 80
  airspeed_mps: 15.8
  loiter_radius_m: 60
  start_en: [0, 800]        # the scan starts at the upper-left corner
  start_heading_deg: 90
wind:
  speed_mps: 4
  from_deg: 20
  turbulence: light
devices:
  - mac: "3c:28:6d:00:00:01"
    position: random
    eirp_dbm: 12
    probe: {model: paper, dt_s: 6, eps_s: 3}
channel:
  model: log_distance
  exponent: 2.5
  loss_1m_db: 40
  shadowing_sigma_db: 5
  decorrelation_m: 50
  fast_fading_sigma_db: 2
  sensitivity_dbm: -90
  loss_curve_width_db: 3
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

# paper-multi with phones that randomise their addresses (issue 14): the same three
# phones, places and probe times, each now an iPhone 11 / Galaxy S21 / Find X3 that
# takes a new random address at every probe (cosim/sim/radio/phones.py). The onboard
# side groups the frames into devices (planner.identity: device, the default here).
name: paper-multi-randomised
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
    probe: {model: paper, dt_s: 6, eps_s: 3, phone: iphone-11, mac_randomisation: true}
  - mac: "a4:50:46:00:00:02"
    position: random
    eirp_dbm: 13
    probe: {model: paper, dt_s: 12, eps_s: 6, phone: galaxy-s21, mac_randomisation: true}
  - mac: "f0:99:bf:00:00:03"
    position: random
    eirp_dbm: 17
    probe: {model: paper, dt_s: 8, eps_s: 4, phone: find-x3, mac_randomisation: true}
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
  multi: max
battery: {capacity_wh: 24, reserve_pct: 20}
budget: {search_s: 1800}

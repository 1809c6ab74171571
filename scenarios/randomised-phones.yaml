# Three phones of different makes that randomise their addresses, as phones sold
# since 2020 do: the onboard side must find the devices behind hundreds of random
# addresses (planner.identity: device, the default when a device randomises).
# The target is the first phone; the others share the sky with it. The paper's
# area, aircraft, channel and probe timing (frames every dT +- eps, the yardstick
# of the shipped scenarios); each phone sends its model's information elements,
# takes a new address at every probe and restarts its sequence counter there
# as iOS 16 / Android 13 do (cosim/sim/radio/phones.py).
# Compare with randomisation off (same schedule, positions and channel draws):
#   cosim compare scenarios/randomised-phones.yaml --runs 60 \
#     --a "devices.0.probe.mac_randomisation=false,devices.1.probe.mac_randomisation=false,devices.2.probe.mac_randomisation=false"
name: randomised-phones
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
  - mac: "3c:28:6d:00:00:01"   # the maker's address, used only with randomisation off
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
target: {device: 0}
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
  silence_dbm: -90
  silence_s: 20
  multi: sequential
  identity: device
battery: {capacity_wh: 24, reserve_pct: 20}
budget: {search_s: 900}

# The microvib lab in containers: the official Zenoh router plus the four services and the
# ADS server from one image. The router reads the same config/router.json5 as the embedded
# router of `microvib lab` (only its listen endpoint differs: containers listen on all
# interfaces of the compose network). Every service connects through the router,
# authenticated as its role (user/password; the router's access-control list in
# config/router.json5 applies to it).
#
# Credentials: the bundled development ones by default. For your own, make a file with
# `python -m microvib.credentials new FILE` and put what it prints into `.env` next to this
# file: MICROVIB_LAB_CREDENTIALS (the router's dictionary, mounted read-only) and
# MICROVIB_PASSWORD_<ROLE> for each service.
name: microvib

x-service: &service
  build: .
  image: microvib:latest
  restart: "no"
  depends_on: [router]
  environment: &env
    MICROVIB_CONNECT: tcp/router:7447
    MICROVIB_RIG: paper
    # 1: every service refuses the bundled development passwords (set it in .env)
    MICROVIB_PRODUCTION: ${MICROVIB_PRODUCTION:-0}

services:
  router:
    image: eclipse/zenoh:1.10.0
    # zenohd resolves a relative dictionary_file against its working directory: give the
    # mounted file's absolute path instead.
    command: ["-c", "/config/router.json5", "-l", "tcp/0.0.0.0:7447",
              "--cfg", 'transport/auth/usrpwd/dictionary_file:"/run/secrets/microvib-credentials"']
    volumes:
      - ./config:/config:ro
      - ${MICROVIB_LAB_CREDENTIALS:-./config/credentials.dev}:/run/secrets/microvib-credentials:ro
    ports:
      - "127.0.0.1:7447:7447"

  # The simulated plant, in profile "sim": `docker compose --profile sim up` is the whole
  # simulated lab; `docker compose up` starts everything but a plant, for an outside driver
  # (services/plant_sim/DRIVER_GUIDE.md) connecting to 127.0.0.1:7447 as role plant.
  plant:
    <<: *service
    profiles: ["sim"]
    command: ["microvib-plant"]
    environment:
      <<: *env
      MICROVIB_USER: plant
      MICROVIB_PASSWORD: ${MICROVIB_PASSWORD_PLANT:-dev-plant-not-secret}
      MICROVIB_PLANT_MODEL: nonlinear

  daq:
    <<: *service
    command: ["microvib-daq"]
    environment:
      <<: *env
      MICROVIB_USER: daq
      MICROVIB_PASSWORD: ${MICROVIB_PASSWORD_DAQ:-dev-daq-not-secret}
      MICROVIB_DAQ_RECORDINGS_DIR: /data/runs
    volumes:
      - ./runs:/data/runs

  controller:
    <<: *service
    command: ["microvib-controller"]
    environment:
      <<: *env
      MICROVIB_USER: controller
      MICROVIB_PASSWORD: ${MICROVIB_PASSWORD_CONTROLLER:-dev-controller-not-secret}
      MICROVIB_CONTROLLER_PACE: realtime
      MICROVIB_CONTROLLER_PLANT_INFO_TIMEOUT_S: "86400"  # an outside plant may come later
      MICROVIB_CONTROLLER_STATUS_PERIOD_S: "0.05"  # 20 Hz: ADS cycle-count notifications

  ui:
    <<: *service
    command: ["microvib-ui"]
    environment:
      <<: *env
      MICROVIB_USER: ui
      MICROVIB_PASSWORD: ${MICROVIB_PASSWORD_UI:-dev-ui-not-secret}
      MICROVIB_UI_HOST: 0.0.0.0
      MICROVIB_UI_PORT: "8080"
    volumes:
      - ./runs:/data/runs:ro
    ports:
      - "127.0.0.1:8080:8080"

  # The emulated PLC as an ADS device (services/controller/ADS.md). ADS has no
  # authentication: the port is published on the host's loopback only, and the server admits
  # the AMS Net ID 127.0.0.1.1.1 (pyads' default on that host) from the compose network.
  ads:
    <<: *service
    command: ["microvib-ads"]
    environment:
      <<: *env
      MICROVIB_USER: ads
      MICROVIB_PASSWORD: ${MICROVIB_PASSWORD_ADS:-dev-ads-not-secret}
      MICROVIB_ADS_HOST: 0.0.0.0
      MICROVIB_ADS_PORT: "48898"
      MICROVIB_ADS_ALLOWED_NET_IDS: '["127.0.0.1.1.1"]'
      MICROVIB_ADS_ALLOWED_HOSTS: '["127.0.0.1/32", "172.16.0.0/12", "192.168.0.0/16"]'
    ports:
      - "127.0.0.1:48898:48898"

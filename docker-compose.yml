# The microvib lab in containers: the official Zenoh router plus the four services from one
# image. The router reads the same config/router.json5 as the embedded router of
# `microvib lab` (only its listen endpoint differs: containers listen on all interfaces of
# the compose network). Every service connects through the router.
name: microvib

x-service: &service
  build: .
  image: microvib:latest
  restart: "no"
  depends_on: [router]
  environment: &env
    MICROVIB_CONNECT: tcp/router:7447
    MICROVIB_RIG: paper

services:
  router:
    image: eclipse/zenoh:1.10.0
    command: ["-c", "/config/router.json5", "-l", "tcp/0.0.0.0:7447"]
    volumes:
      - ./config:/config:ro
    ports:
      - "127.0.0.1:7447:7447"

  plant:
    <<: *service
    command: ["microvib-plant"]
    environment:
      <<: *env
      MICROVIB_PLANT_MODEL: nonlinear

  daq:
    <<: *service
    command: ["microvib-daq"]
    environment:
      <<: *env
      MICROVIB_DAQ_RECORDINGS_DIR: /data/runs
    volumes:
      - ./runs:/data/runs

  controller:
    <<: *service
    command: ["microvib-controller"]
    environment:
      <<: *env
      MICROVIB_CONTROLLER_PACE: realtime

  ui:
    <<: *service
    command: ["microvib-ui"]
    environment:
      <<: *env
      MICROVIB_UI_HOST: 0.0.0.0
      MICROVIB_UI_PORT: "8080"
    volumes:
      - ./runs:/data/runs:ro
    ports:
      - "127.0.0.1:8080:8080"

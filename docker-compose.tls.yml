# Mutual TLS between the lab's nodes: `docker compose -f docker-compose.yml -f
# docker-compose.tls.yml --profile sim up`. Make the certificates first, naming the router's
# host as the services reach it (here the compose service `router`; add the RT box's and the
# desk PC's names for a lab split over hosts):
#
#     python -m microvib.tls make certs --host router
#
# The router (zenohd) then listens on TLS only and asks every client for a certificate of
# the lab CA (enable_mtls); each service connects to tls/router:7447 with its role's
# certificate. User/password authentication and the access-control list stay as they are.
services:
  router:
    command: ["-c", "/config/router.json5", "-l", "tls/0.0.0.0:7447",
              "--cfg", 'transport/auth/usrpwd/dictionary_file:"/run/secrets/microvib-credentials"',
              "--cfg", 'transport/link/tls/root_ca_certificate:"/certs/ca.pem"',
              "--cfg", 'transport/link/tls/listen_certificate:"/certs/router.pem"',
              "--cfg", 'transport/link/tls/listen_private_key:"/certs/router.key"',
              "--cfg", "transport/link/tls/enable_mtls:true"]
    volumes:
      - ./certs:/certs:ro
  plant:
    environment:
      MICROVIB_CONNECT: tls/router:7447
      MICROVIB_TLS_ROOT_CA: /certs/ca.pem
      MICROVIB_TLS_CERT: /certs/plant.pem
      MICROVIB_TLS_KEY: /certs/plant.key
    volumes:
      - ./certs:/certs:ro
  daq:
    environment:
      MICROVIB_CONNECT: tls/router:7447
      MICROVIB_TLS_ROOT_CA: /certs/ca.pem
      MICROVIB_TLS_CERT: /certs/daq.pem
      MICROVIB_TLS_KEY: /certs/daq.key
    volumes:
      - ./runs:/data/runs
      - ./certs:/certs:ro
  controller:
    environment:
      MICROVIB_CONNECT: tls/router:7447
      MICROVIB_TLS_ROOT_CA: /certs/ca.pem
      MICROVIB_TLS_CERT: /certs/controller.pem
      MICROVIB_TLS_KEY: /certs/controller.key
    volumes:
      - ./certs:/certs:ro
  ui:
    environment:
      MICROVIB_CONNECT: tls/router:7447
      MICROVIB_TLS_ROOT_CA: /certs/ca.pem
      MICROVIB_TLS_CERT: /certs/ui.pem
      MICROVIB_TLS_KEY: /certs/ui.key
    volumes:
      - ./runs:/data/runs:ro
      - ./certs:/certs:ro
  ads:
    environment:
      MICROVIB_CONNECT: tls/router:7447
      MICROVIB_TLS_ROOT_CA: /certs/ca.pem
      MICROVIB_TLS_CERT: /certs/ads.pem
      MICROVIB_TLS_KEY: /certs/ads.key
    volumes:
      - ./certs:/certs:ro

# pegtwin on one machine: the broker and one container per service, all from deploy/Dockerfile.
#   docker compose up --build        then open http://localhost:8080
#   docker compose up --scale animator=3 --scale renderer=2    (instances split games by claims)
# Ports are published on 127.0.0.1 only; PEGTWIN_BIND=0.0.0.0 docker compose up publishes them on every
# interface (an anonymous read-write broker on the LAN: see the README's Deployment section).
# tests/unit/test_compose_stack.py checks every command, port and variable here against the CLI.
name: pegtwin

x-service: &service
  image: pegtwin:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  depends_on:
    mosquitto:
      condition: service_healthy
  environment:
    PEGTWIN_LOG_LEVEL: INFO
    PEGTWIN_CONNECT_TIMEOUT: "30"

services:
  mosquitto:
    image: eclipse-mosquitto:2
    restart: unless-stopped
    volumes:
      - ./deploy/mosquitto:/mosquitto/config:ro
      - mosquitto-data:/mosquitto/data
    ports:
      - "${PEGTWIN_BIND:-127.0.0.1}:1883:1883"
      - "${PEGTWIN_BIND:-127.0.0.1}:9001:9001"
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-t", "$$SYS/broker/uptime", "-C", "1", "-W", "3"]
      interval: 5s
      timeout: 5s
      retries: 10

  solver:
    <<: *service
    command: ["solver", "--broker", "mqtt://mosquitto:1883"]
    volumes:
      - solver-cache:/data

  planner:
    <<: *service
    command: ["planner", "--broker", "mqtt://mosquitto:1883"]
    depends_on:
      mosquitto:
        condition: service_healthy
      solver:
        condition: service_started

  animator:
    <<: *service
    command: ["animator", "--broker", "mqtt://mosquitto:1883"]

  renderer:
    <<: *service
    command: ["renderer", "--broker", "mqtt://mosquitto:1883"]

  gateway:
    <<: *service
    command: ["gateway", "--broker", "mqtt://mosquitto:1883", "--host", "0.0.0.0", "--port", "8080"]
    ports:
      - "${PEGTWIN_BIND:-127.0.0.1}:8080:8080"
    healthcheck:
      test: ["CMD", "python", "-c",
             "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8080/healthz', timeout=3).status != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5

volumes:
  mosquitto-data:
  solver-cache:

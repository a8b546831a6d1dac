# pegtwin on a 3-node EMQX cluster, several replicas of every service.
#   docker compose -f deploy/cluster/docker-compose.yml up --build
# Each service group talks to a different EMQX node; the cluster routes messages between nodes,
# shared subscriptions ($share/<service>/...) split game requests across solvers on any node, and
# retained claims (bus.ownership) keep each game on exactly one instance of every service.
# Ports are published on 127.0.0.1 only unless PEGTWIN_BIND=0.0.0.0 is set (see README.md here).
# tests/unit/test_compose_stack.py checks this file against the CLI too, and every EMQX_* setting
# against deploy/cluster/emqx-keys.txt (EMQX 5's documented configuration keys).
name: pegtwin-cluster

x-emqx: &emqx
  image: emqx/emqx:5.8
  restart: unless-stopped
  healthcheck:
    test: ["CMD", "emqx", "ctl", "status"]
    interval: 5s
    timeout: 5s
    retries: 20

x-emqx-env: &emqx-env
  EMQX_NODE__COOKIE: "${PEGTWIN_EMQX_COOKIE:-pegtwin-cluster}"
  EMQX_CLUSTER__DISCOVERY_STRATEGY: static
  EMQX_CLUSTER__STATIC__SEEDS: "[emqx@node1.emqx.pegtwin, emqx@node2.emqx.pegtwin, emqx@node3.emqx.pegtwin]"
  EMQX_MQTT__MAX_MQUEUE_LEN: "100000"
  EMQX_MQTT__MAX_INFLIGHT: "200"
  EMQX_MQTT__MAX_PACKET_SIZE: 16MB
  EMQX_MQTT__MQUEUE_STORE_QOS0: "false"
  EMQX_LISTENERS__TCP__DEFAULT__TCP_OPTIONS__NODELAY: "true"

x-service: &service
  image: pegtwin:latest
  build:
    context: ../..
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  depends_on:
    emqx1:
      condition: service_healthy
    emqx2:
      condition: service_healthy
    emqx3:
      condition: service_healthy
  environment:
    PEGTWIN_LOG_LEVEL: INFO
    PEGTWIN_CONNECT_TIMEOUT: "30"

services:
  emqx1:
    <<: *emqx
    hostname: node1.emqx.pegtwin
    environment:
      <<: *emqx-env
      EMQX_NODE__NAME: emqx@node1.emqx.pegtwin
    networks:
      pegtwin:
        aliases: [node1.emqx.pegtwin]
    ports:
      - "${PEGTWIN_BIND:-127.0.0.1}:1883:1883"
      - "${PEGTWIN_BIND:-127.0.0.1}:18083:18083"

  emqx2:
    <<: *emqx
    hostname: node2.emqx.pegtwin
    environment:
      <<: *emqx-env
      EMQX_NODE__NAME: emqx@node2.emqx.pegtwin
    networks:
      pegtwin:
        aliases: [node2.emqx.pegtwin]

  emqx3:
    <<: *emqx
    hostname: node3.emqx.pegtwin
    environment:
      <<: *emqx-env
      EMQX_NODE__NAME: emqx@node3.emqx.pegtwin
    networks:
      pegtwin:
        aliases: [node3.emqx.pegtwin]

  solver:
    <<: *service
    command: ["solver", "--broker", "mqtt://node1.emqx.pegtwin:1883", "--protocol", "5"]
    deploy:
      replicas: 2
    volumes:
      - solver-cache:/data  # one table for all replicas: it is built in a private folder and renamed into place
    networks: [pegtwin]

  planner:
    <<: *service
    command: ["planner", "--broker", "mqtt://node2.emqx.pegtwin:1883", "--protocol", "5"]
    deploy:
      replicas: 2
    networks: [pegtwin]

  animator:
    <<: *service
    command: ["animator", "--broker", "mqtt://node3.emqx.pegtwin:1883", "--protocol", "5"]
    deploy:
      replicas: 3
    networks: [pegtwin]

  renderer:
    <<: *service
    command: ["renderer", "--broker", "mqtt://node1.emqx.pegtwin:1883", "--protocol", "5"]
    deploy:
      replicas: 2
    networks: [pegtwin]

  gateway:
    <<: *service
    command: ["gateway", "--broker", "mqtt://node2.emqx.pegtwin:1883", "--protocol", "5",
              "--host", "0.0.0.0", "--port", "8080"]
    deploy:
      replicas: 2
    ports:
      - "${PEGTWIN_BIND:-127.0.0.1}:8080-8081:8080"
    networks: [pegtwin]

networks:
  pegtwin:

volumes:
  solver-cache:

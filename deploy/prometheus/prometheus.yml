# Prometheus for the compose stack: one target, the gateway, whose /metrics carries every live service
# instance's series (reported over the bus) with `service` and `instance` labels.
# honor_labels keeps those labels: without it Prometheus would rename them exported_instance and
# exported_service and put the gateway's own address in `instance`.
global:
  scrape_interval: 5s
  evaluation_interval: 15s

scrape_configs:
  - job_name: pegtwin
    honor_labels: true
    metrics_path: /metrics
    static_configs:
      - targets: ["gateway:8080"]

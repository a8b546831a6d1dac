# Loads the dashboards in /var/lib/grafana/dashboards (deploy/grafana/dashboards in the repository).
apiVersion: 1
providers:
  - name: pegtwin
    folder: pegtwin
    type: file
    disableDeletion: true
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards

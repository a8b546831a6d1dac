# The compose stack's Prometheus, under the uid the pegtwin dashboard's panels name.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: pegtwin-prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false

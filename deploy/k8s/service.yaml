# ClusterIP Service for the gRPC API and the metrics port (scraped through the ServiceMonitor).
apiVersion: v1
kind: Service
metadata:
  name: d3flow-eval
  labels: {app.kubernetes.io/name: d3flow-eval}
spec:
  selector: {app.kubernetes.io/name: d3flow-eval}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, protocol: TCP, appProtocol: grpc}
    - {name: metrics, port: 9464, targetPort: metrics, protocol: TCP}

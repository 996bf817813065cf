# Example secrets (replace the values; never commit real ones): the bearer token and the TLS pair the Deployment
# mounts. Create the TLS one with: kubectl create secret tls d3flow-eval-tls --cert=tls.crt --key=tls.key
apiVersion: v1
kind: Secret
metadata:
  name: d3flow-eval-token
type: Opaque
stringData:
  token: change-me

# The bearer token every RPC but health must carry (and Prometheus sends to /metrics), and the operator
# token Shutdown and Checkpoint need, which only the learner pod mounts: a worker holds the first and
# cannot stop the run. Not part of the kustomization, so that no known token is ever deployed: create
# the real ones (pods wait in ContainerCreating until they exist) with
#   kubectl create secret generic rewardmux-token --from-literal=token="$(openssl rand -hex 32)"
#   kubectl create secret generic rewardmux-admin-token --from-literal=token="$(openssl rand -hex 32)"
# This file shows their shape only.
apiVersion: v1
kind: Secret
metadata:
  name: rewardmux-token
  labels:
    app.kubernetes.io/name: rewardmux
type: Opaque
stringData:
  token: replace-with-a-long-random-string
---
apiVersion: v1
kind: Secret
metadata:
  name: rewardmux-admin-token
  labels:
    app.kubernetes.io/name: rewardmux
type: Opaque
stringData:
  token: replace-with-another-long-random-string

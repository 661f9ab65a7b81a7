# The bearer token every RPC but health must carry. Not part of the kustomization, so that no known
# token is ever deployed: create the real one (pods wait in ContainerCreating until it exists) with
#   kubectl create secret generic rewardmux-token --from-literal=token="$(openssl rand -hex 32)"
# This file shows its shape only.
apiVersion: v1
kind: Secret
metadata:
  name: rewardmux-token
  labels:
    app.kubernetes.io/name: rewardmux
type: Opaque
stringData:
  token: replace-with-a-long-random-string

# kubectl apply -k deploy/k8s   (after creating the rewardmux-token and rewardmux-admin-token Secrets:
# see secret.example.yaml)
# Overlays set the namespace, the image (`images:`), the worker replicas and the run config.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - learner-service.yaml
  - learner-statefulset.yaml
  - worker-deployment.yaml

# An experiment grid as a Kubernetes Indexed Job: one pod per run (`rewardmux experiment --only
# $JOB_COMPLETION_INDEX`), every pod writing its run folder on one shared volume; then `report-job.yaml`
# writes the report over the volume. `completions` must equal the plan's run count:
#   rewardmux experiment --config configs/experiments/figure1.toml --plan | wc -l      # 60
# (a test checks it). Apply the grid, wait, then the report:
#   kubectl apply -k deploy/k8s/experiment
#   kubectl wait --for=condition=complete job/rewardmux-experiment --timeout=24h
#   kubectl apply -f deploy/k8s/experiment/report-job.yaml
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - pvc.yaml
  - job.yaml

# The experiment folder every run pod and the report job share: ReadWriteMany (NFS, CephFS, EFS, …).
# One figure1 grid with its trained networks takes ~60 MB.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: rewardmux-experiments
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: experiment
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 1Gi

# After the grid's Job completes: report.md, learning curves and selector maps from the saved runs.
apiVersion: batch/v1
kind: Job
metadata:
  name: rewardmux-experiment-report
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: experiment
spec:
  backoffLimit: 2
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rewardmux
        app.kubernetes.io/component: experiment
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: report
          image: rewardmux:0.1.0
          args:
            - report
            - /data/figure1
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: rewardmux-experiments

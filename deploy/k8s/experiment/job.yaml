# One pod per run of the grid: index i trains run i of `rewardmux experiment --plan` into the shared
# folder and stops. A pod that dies is retried (backoffLimitPerIndex) and continues from its run's
# checkpoint; a completed run is skipped. Each run uses one core (one libtorch thread).
apiVersion: batch/v1
kind: Job
metadata:
  name: rewardmux-experiment
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: experiment
spec:
  completionMode: Indexed
  completions: 60
  parallelism: 8
  backoffLimitPerIndex: 3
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
        - name: run
          image: rewardmux:0.1.0
          args:
            - experiment
            - --config=/etc/rewardmux/configs/experiments/figure1.toml
            - --out=/data/figure1
            - --only=$(JOB_COMPLETION_INDEX)
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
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

# A grid over an environment that Python workers bring (configs/experiments/acrobot.toml: Gymnasium's
# Acrobot-v1), one pod per run as in job.yaml. Each pod holds the run's learner (`rewardmux experiment
# --only i --learner-listen`, in lockstep) and, as a native sidecar (an init container that keeps
# running; Kubernetes 1.29 and later), the Python worker that steps the environment for it over the
# pod's loopback. The worker's arguments are the config's `[env.external] worker` (a test checks
# them); when the run ends the learner's container exits and Kubernetes stops the worker. Apply it as
# job.yaml is applied, with the pvc.yaml of this folder:
#   kubectl apply -f deploy/k8s/experiment/pvc.yaml -f deploy/k8s/experiment/external-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: rewardmux-experiment-acrobot
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: experiment
spec:
  completionMode: Indexed
  completions: 20
  parallelism: 4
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
      initContainers:
        - name: worker
          image: rewardmux-python-worker:0.1.0
          restartPolicy: Always
          args:
            - --learner=http://127.0.0.1:50051
            - --env=Acrobot-v1
            - --signals=python/examples/acrobot_signals.py
            - --listen=0.0.0.0:50052
          startupProbe:
            grpc:
              port: 50052
            periodSeconds: 2
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              cpu: "1"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      containers:
        - name: run
          image: rewardmux:0.1.0
          args:
            - experiment
            - --config=/etc/rewardmux/configs/experiments/acrobot.toml
            - --out=/data/acrobot
            - --only=$(JOB_COMPLETION_INDEX)
            - --learner-listen=127.0.0.1:50051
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

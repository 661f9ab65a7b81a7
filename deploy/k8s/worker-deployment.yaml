# Rollout workers: the replica count is the scaling knob. Each registers with the learner pod, streams
# transitions and receives weights; a restarted or rescheduled worker simply registers again.
#
# The image is the lean worker (deploy/docker/Dockerfile, target `worker`): no libtorch, ~19.5 MB.
# Sizing (scripts/measure-footprint.sh, 2 cores, noisy): peak RSS 11 MiB for CartPole (the libtorch-linked
# `rewardmux worker` took 119 MiB in the same run); CPU 0.01-0.07 cores: the learner's update rate, not
# the workers, bounds a run.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: rewardmux-worker
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: rewardmux
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rewardmux
        app.kubernetes.io/component: worker
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: worker
          image: rewardmux-worker:0.1.0
          args:
            - --learner=http://rewardmux-learner-0.rewardmux-learner:50051
            - --num-envs=4
            - --listen=0.0.0.0:50052
            - --metrics-listen=0.0.0.0:9464
            - --token-file=/etc/rewardmux-token/token
            - --name=$(POD_NAME)
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          ports:
            - name: status
              containerPort: 50052
            - name: metrics
              containerPort: 9464
          readinessProbe:
            grpc:
              port: 50052
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50052
            initialDelaySeconds: 10
            periodSeconds: 10
          resources:
            requests:
              cpu: 250m
              memory: 32Mi
            limits:
              cpu: "1"
              memory: 128Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: token
              mountPath: /etc/rewardmux-token
              readOnly: true
      volumes:
        - name: token
          secret:
            secretName: rewardmux-token

# One learner: replay, training, weights push, checkpoints on a persistent volume. A restarted pod
# runs the same command; --auto-resume continues from the volume's latest checkpoint.
#
# Sizing, from scripts/measure-footprint.sh on a 2-core machine (noisy): the learner's peak RSS was
# 141 MiB (CartPole) and 162 MiB (Reacher), mostly libtorch; replay at its 50 000-transition capacity
# adds 3-6 MB. Training is one libtorch thread plus gRPC: one core busy, a second one helps ingest.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rewardmux-learner
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: learner
spec:
  serviceName: rewardmux-learner
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rewardmux
      app.kubernetes.io/component: learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rewardmux
        app.kubernetes.io/component: learner
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM makes the learner write a final checkpoint before it exits.
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: learner
          image: rewardmux:0.1.0
          args:
            - learner
            - --config=/etc/rewardmux/run.toml
            - --listen=0.0.0.0:50051
            - --metrics-listen=0.0.0.0:9464
            - --out=/var/lib/rewardmux/run
            - --auto-resume
            - --token-file=/etc/rewardmux-token/token
            - --admin-token-file=/etc/rewardmux-admin-token/token
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/rewardmux
              readOnly: true
            - name: token
              mountPath: /etc/rewardmux-token
              readOnly: true
            - name: admin-token
              mountPath: /etc/rewardmux-admin-token
              readOnly: true
            - name: data
              mountPath: /var/lib/rewardmux
      volumes:
        - name: config
          configMap:
            name: rewardmux-config
        - name: token
          secret:
            secretName: rewardmux-token
        - name: admin-token
          secret:
            secretName: rewardmux-admin-token
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            # Each checkpoint holds replay and networks: 3-8 MB for the shipped configs.
            storage: 5Gi

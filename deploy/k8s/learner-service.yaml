# Headless: each worker resolves the learner pod itself (rewardmux-learner-0.rewardmux-learner) and
# keeps one long-lived HTTP/2 connection to it. Through a ClusterIP those streams would not balance
# anyway, and there is exactly one learner.
apiVersion: v1
kind: Service
metadata:
  name: rewardmux-learner
  labels:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: learner
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: rewardmux
    app.kubernetes.io/component: learner
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: metrics
      port: 9464
      targetPort: metrics

# The learner: PPO on the actors' batches, policy distribution, progress for the coordinator.
# One replica, never two at once (strategy Recreate): it owns the checkpoint on its volume, and a
# restarted learner resumes from it (same policy version, same accepted-sample count).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: bootfly-learner-data
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: learner
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: bootfly-learner
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: learner
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: bootfly
      app.kubernetes.io/component: learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bootfly
        app.kubernetes.io/component: learner
    spec:
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: learner
          image: bootfly:0.1.0
          imagePullPolicy: IfNotPresent
          command: [bootfly]
          # /data/learner: config.toml (resolved), checkpoint/ (resumed from), policy.bin (final).
          args:
            - learner
            - --config
            - /etc/bootfly/run.toml
            - --listen
            - 0.0.0.0:50052
            - --run-dir
            - /data/learner
          env:
            - name: BOOTFLY_TOKEN
              valueFrom:
                secretKeyRef:
                  name: bootfly-token
                  key: token
          ports:
            - name: grpc
              containerPort: 50052
          # Not `grpc:` probes: gRPC health sits behind the token like every RPC here, and a kubelet
          # gRPC probe cannot send one. The port accepting connections is what can be checked.
          readinessProbe:
            tcpSocket:
              port: grpc
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: grpc
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - name: run-config
              mountPath: /etc/bootfly
              readOnly: true
            - name: data
              mountPath: /data
      volumes:
        - name: run-config
          configMap:
            name: bootfly-run-config
        - name: data
          persistentVolumeClaim:
            claimName: bootfly-learner-data
---
apiVersion: v1
kind: Service
metadata:
  name: bootfly-learner
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: learner
spec:
  selector:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: learner
  ports:
    - name: grpc
      port: 50052
      targetPort: grpc
      appProtocol: kubernetes.io/h2c

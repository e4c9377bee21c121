# The coordinator: actor registry and leases, the status API, evaluations, the MCAP run log.
# It hands its `--learner` address to every actor that registers, so that is the learner
# Service's DNS name. One replica (strategy Recreate); run.mcap lands on its volume.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: bootfly-coordinator-data
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: coordinator
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: bootfly-coordinator
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: coordinator
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: bootfly
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bootfly
        app.kubernetes.io/component: coordinator
    spec:
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: coordinator
          image: bootfly:0.1.0
          imagePullPolicy: IfNotPresent
          command: [bootfly]
          # /data/run/run.mcap: /config, /status, /eval and one channel per learner metric.
          args:
            - coordinator
            - --config
            - /etc/bootfly/run.toml
            - --learner
            - bootfly-learner:50052
            - --listen
            - 0.0.0.0:50051
            - --run-dir
            - /data/run
          env:
            - name: BOOTFLY_TOKEN
              valueFrom:
                secretKeyRef:
                  name: bootfly-token
                  key: token
          ports:
            - name: grpc
              containerPort: 50051
          # Not `grpc:` probes: gRPC health sits behind the token and a kubelet gRPC probe cannot
          # send one. Ready = an authenticated GetStatus answers (`bootfly status` reads
          # BOOTFLY_TOKEN); alive = the port accepts connections.
          readinessProbe:
            exec:
              command: [bootfly, status, --addr, 127.0.0.1:50051]
            periodSeconds: 10
            timeoutSeconds: 5
          livenessProbe:
            tcpSocket:
              port: grpc
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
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
            claimName: bootfly-coordinator-data
---
apiVersion: v1
kind: Service
metadata:
  name: bootfly-coordinator
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: coordinator
spec:
  selector:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c

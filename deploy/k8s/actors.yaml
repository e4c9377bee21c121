# Actors: stateless rollout workers. Scale with
#   kubectl scale deployment/bootfly-actor --replicas=N
# Each registers with the coordinator Service, gets the learner's address from it, streams
# batches to the learner and stops on the coordinator's STOP. Killing one loses at most its unsent
# batch. No probes: an actor serves no port (a stuck one is declared dead by its lease).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: bootfly-actor
  labels:
    app.kubernetes.io/name: bootfly
    app.kubernetes.io/component: actor
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: bootfly
      app.kubernetes.io/component: actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bootfly
        app.kubernetes.io/component: actor
    spec:
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: actor
          image: bootfly:0.1.0
          imagePullPolicy: IfNotPresent
          command: [bootfly]
          # The pod name, not actor-PID: every container's PID is 1.
          args:
            - actor
            - --coordinator
            - bootfly-coordinator:50051
            - --threads
            - "1"
            - --name
            - $(POD_NAME)
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: BOOTFLY_TOKEN
              valueFrom:
                secretKeyRef:
                  name: bootfly-token
                  key: token
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]

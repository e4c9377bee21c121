# The shared token. Every server here listens on 0.0.0.0, which bootfly refuses without a token
# (the bind policy, transport/src/bind.rs), and every client (coordinator → learner, actors →
# coordinator and learner) sends it as `authorization: Bearer <token>`. All containers read it
# from BOOTFLY_TOKEN. Tokens are visible ASCII without spaces.
#
# REPLACE the placeholder before a real run, e.g.
#   kubectl create secret generic bootfly-token --from-literal=token="$(openssl rand -hex 32)" \
#     --dry-run=client -o yaml | kubectl apply -f -
# and restart the pods (kubectl rollout restart deployment -l app.kubernetes.io/name=bootfly).
apiVersion: v1
kind: Secret
metadata:
  name: bootfly-token
  labels:
    app.kubernetes.io/name: bootfly
type: Opaque
stringData:
  token: replace-me-with-a-random-token

# softspin score as a Kubernetes Indexed Job: pod I of N scores shard I/N of the trial list
# (JOB_COMPLETION_INDEX, with SOFTSPIN_SHARD_COUNT = completions) into its own tables beside
# --out, with the mask cache on a volume every pod shares (ReadWriteMany: NFS, CephFS, ...).
# Afterwards, in any pod with the volume: softspin merge /data/scores/scores.parquet /data/scores
#
#   kubectl apply -f scripts/slurm/score-indexed-job.yaml
#   kubectl get pods -l job-name=softspin-score -w          # watch
#   kubectl get job softspin-score -o jsonpath='{.status.failedIndexes}'
#
# A failed index is retried on its own (backoffLimitPerIndex, Kubernetes 1.29+); a pod whose
# shard is already finished exits at once, so re-applying the Job after deleting it redoes
# only the missing shards. Keep completions and SOFTSPIN_SHARD_COUNT equal.
apiVersion: batch/v1
kind: Job
metadata:
  name: softspin-score
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 2
  maxFailedIndexes: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: score
          # An image with the softspin binary and ONNX Runtime (libonnxruntime.so); build it
          # from this repository (cargo build --release) on a Debian base.
          image: registry.example.org/softspin:latest
          command: ["softspin"]
          args:
            - score
            - /data/trials
            - --out
            - /data/scores/scores.parquet
            - --frames
            - /data/scores/frames.parquet
            - --cache
            - /data/cache
            - --jobs
            - "2"
          env:
            - name: SOFTSPIN_SHARD_COUNT
              value: "16"
            - name: ORT_DYLIB_PATH
              value: /usr/local/lib/libonnxruntime.so
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              cpu: "2"
              memory: 4Gi
              # nvidia.com/gpu: 1   # with --device cuda and a GPU build of ONNX Runtime
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: softspin-data

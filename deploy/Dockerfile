# reyes-farm: one image for the master, the workers and the client commands.
#
#   docker build -f deploy/Dockerfile -t reyes-farm .
#   docker run --rm -p 50051:50051 -v reyes-data:/data reyes-farm master
#   docker run --rm -e REYES_MASTER=http://master:50051 reyes-farm worker
#
# Stage 1 compiles a release build (protox compiles the .proto in pure Rust: no protoc needed).
FROM rust:1.88-bookworm AS build
WORKDIR /src
# The whole workspace (see Dockerfile.dockerignore); the cache mounts keep the registry and
# the target folder between builds, so only changed crates recompile.
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p reyes-cli \
 && cp target/release/reyes /usr/local/bin/reyes

# Stage 2: a small runtime image, run as an unprivileged user.
FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates tini \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --create-home --home-dir /data --uid 10001 reyes
COPY --from=build /usr/local/bin/reyes /usr/local/bin/reyes
USER reyes
WORKDIR /data
VOLUME ["/data"]
EXPOSE 50051
# tini forwards SIGTERM, so `docker stop` drains a worker (it finishes its buckets, then leaves)
# and stops a master gracefully.
ENTRYPOINT ["/usr/bin/tini", "--", "/usr/local/bin/reyes"]
CMD ["master", "--listen", "0.0.0.0:50051", "--data-dir", "/data"]

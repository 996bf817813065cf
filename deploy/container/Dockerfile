# d3flow container: Debian 12 with the packages of scripts/setup.sh, a Release build, `d3flow serve` as entry.
# Build from the repository root:  docker build -f deploy/container/Dockerfile -t d3flow:0.1.0 .
# (Not built in CI here: the development machine has no docker. The runtime stage reuses the dependency stage
# rather than listing Debian's runtime package names separately, trading image size for certainty.)
FROM debian:12 AS deps
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
COPY scripts/setup.sh scripts/setup.sh
# setup.sh --no-build installs exactly the package list the developers use (and sudo is not needed as root).
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends ca-certificates && \
    bash scripts/setup.sh --no-build && rm -rf /var/lib/apt/lists/*

FROM deps AS build
WORKDIR /src
COPY . .
RUN cmake -S . -B /build -DCMAKE_BUILD_TYPE=Release -DD3FLOW_BUILD_TESTS=OFF && \
    cmake --build /build -j"$(nproc)" --target d3flow && \
    mkdir -p /opt/d3flow/bin /opt/d3flow/lib && cp /build/bin/d3flow /opt/d3flow/bin/ && \
    find /build -name '*.so*' -exec cp -P {} /opt/d3flow/lib/ \; && \
    if [ -d models ]; then cp -r models /opt/d3flow/models; fi

FROM deps AS runtime
COPY --from=build /opt/d3flow /opt/d3flow
ENV LD_LIBRARY_PATH=/opt/d3flow/lib PATH=/opt/d3flow/bin:$PATH
RUN useradd --uid 10001 --create-home d3flow && mkdir -p /var/lib/d3flow/state && chown 10001 /var/lib/d3flow/state
# The durable job store (SQLite jobs.db + kept uploads); mount a volume here so jobs outlive the container.
ENV D3FLOW_STATE_DIR=/var/lib/d3flow/state
VOLUME /var/lib/d3flow/state
USER 10001
EXPOSE 50051 9464
ENTRYPOINT ["d3flow"]
CMD ["serve", "--address=0.0.0.0:50051", "--metrics-host=0.0.0.0", "--metrics-port=9464"]

# The OCU image: the same install as the README (pip install of this repo), running `ocu serve`.
# Build: docker build -t circulant-ocu .   Run: docker run --network host circulant-ocu
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app

COPY pyproject.toml README.md ./
COPY firmware_rules ./firmware_rules
COPY sitl ./sitl
COPY ocu ./ocu
COPY configs ./configs
RUN pip install . && useradd --system --home /data ocu && mkdir -p /data && chown ocu /data

USER ocu
VOLUME ["/data"]
EXPOSE 8080/tcp 14550/udp
# Bound to 127.0.0.1 by default, as the service itself; with --network host that is the host's
# loopback. Set OCU_HOST=0.0.0.0 deliberately to expose the API beyond the machine.
ENV OCU_DB_PATH=/data/ocu-state.sqlite
ENTRYPOINT ["ocu"]
CMD ["serve", "--config", "configs/example.toml"]

# One image for every sensorimotor container (see docker-compose.yml); each runs one
# `sensorimotor serve ...` command.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/opt/numba-cache
WORKDIR /app
# pybullet builds from source on slim images without a wheel for the platform
RUN apt-get update && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
COPY . /app
# The PSOM search is compiled by numba; compile it into the image so no container does.
RUN pip install /app && python -c "from sensorimotor.psom import compile_search; compile_search()" \
    && chmod -R a+rX /opt/numba-cache && useradd --create-home --uid 10001 sensorimotor \
    && mkdir -p /data/models /data/recordings /data/cache \
    && chown sensorimotor /data/models /data/recordings /data/cache
USER sensorimotor
EXPOSE 7447 8000
CMD ["sensorimotor", "--help"]

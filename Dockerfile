# One image for every sensorimotor container (see docker-compose.yml); each runs one
# `sensorimotor serve ...` command.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
# pybullet builds from source on slim images without a wheel for the platform
RUN apt-get update && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
COPY . /app
RUN pip install /app && useradd --create-home --uid 10001 sensorimotor \
    && mkdir -p /data/models /data/recordings \
    && chown sensorimotor /data/models /data/recordings
USER sensorimotor
EXPOSE 7447 8000
CMD ["sensorimotor", "--help"]

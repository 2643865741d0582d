# One image for the four microvib services; docker-compose picks the entry point per service.
FROM python:3.11-slim
WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir -e . && useradd --create-home microvib && mkdir -p /data/runs \
    && chown microvib /data/runs
USER microvib
ENV PYTHONUNBUFFERED=1

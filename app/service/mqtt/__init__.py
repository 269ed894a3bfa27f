"""The farm's MQTT link: topics and messages (``topics``), the on-disk outbox (``outbox``),
which attempts are stored (``capture``) and the client (``link``); docs/mqtt.md."""

from app.service.mqtt.link import MqttLink, start_link

__all__ = ["MqttLink", "start_link"]
